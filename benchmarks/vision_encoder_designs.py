"""Stereo vision encoder designs, compared by their pose error on held-out episodes.

For each task and design it runs the pretraining that ``embodied pretrain-encoders --vision``
runs (:func:`embodied_algos.residual_sac.pretrain_vision.pretrain_vision_encoder`: seeded planner
and random rollouts, training seeds 0.., held-out seeds 100000..) on the same collected frames
(cached in ``--cache-dir``), and reports the held-out pose error of each design's features beside
two anchors measured on the same frames in the same run: the training mean pose (no vision) and
the planner's own pose estimate (the default pose-estimate noise). The pose design is scored by
its head and by a ridge probe on its features, the autoencoder by a ridge probe on its latent.
Results are merged into ``--out`` (one entry per task and design), so designs can run one at a time.

    python benchmarks/vision_encoder_designs.py --task rj45 --designs pose autoencoder
    python benchmarks/vision_encoder_designs.py --task sfp --designs pose \
        --ship                      # the pose weights go to embodied_algos/residual_sac/weights/
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from results_io import write_json  # noqa: E402

from embodied_algos.residual_sac.pretrain_vision import pretrain_vision_encoder, summary_lines  # noqa: E402
from embodied_algos.residual_sac.vision import WEIGHTS_DIR  # noqa: E402

ENV_IDS = {"rj45": "embodied_envs/RJ45InsertionVision-v0", "sfp": "embodied_envs/SFPInsertionVision-v0"}
SUBSETS = ("all", "near_mouth", "far")


def table_rows(entry: dict) -> list[dict]:
    """One row per (features, scoring) of a design entry, plus the anchors, for every subset."""
    rows = []
    sources = [(f"{entry['design']}: {k}", v) for k, v in entry["heldout_errors"].items()]
    sources += [(f"anchor: {k}", v) for k, v in entry["reference_errors"].items()]
    for name, errors in sources:
        for subset in SUBSETS:
            e = errors.get(subset, {})
            if e.get("n"):
                rows.append({"task": entry["task"], "estimate": name, "subset": subset, "n": e["n"],
                             "pos_mm_mean": round(e["pos_mm_mean"], 3), "pos_mm_median": round(e["pos_mm_median"], 3),
                             "rot_deg_mean": round(e["rot_deg_mean"], 3), "rot_deg_median": round(e["rot_deg_median"], 3)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", choices=sorted(ENV_IDS), required=True)
    parser.add_argument("--designs", nargs="+", choices=("pose", "autoencoder"), default=["pose", "autoencoder"])
    parser.add_argument("--episodes", type=int, default=120)
    parser.add_argument("--heldout-episodes", type=int, default=24)
    parser.add_argument("--epochs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--cache-dir", default="/tmp/embodied_vision_frames")
    parser.add_argument("--weights-dir", default="/tmp/embodied_vision_weights", help="where each design's weights go")
    parser.add_argument("--ship", action="store_true",
                        help="write the pose design's weights and JSON to embodied_algos/residual_sac/weights/")
    parser.add_argument("--out", default="benchmarks/results/vision_encoder_designs.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    result = json.loads(out.read_text()) if out.is_file() else {"entries": {}}
    for design in args.designs:
        ship = args.ship and design == "pose"
        weights = (WEIGHTS_DIR / f"{args.task}_vision.pt" if ship
                   else Path(args.weights_dir) / f"{args.task}_vision_{design}.pt")
        out_arg = weights.relative_to(Path.cwd()) if weights.is_relative_to(Path.cwd()) else weights
        command = (f"embodied pretrain-encoders --vision --design {design} --env {ENV_IDS[args.task]} "
                   f"--episodes {args.episodes} --heldout-episodes {args.heldout_episodes} --epochs {args.epochs} "
                   f"--seed {args.seed} --out {out_arg}")
        meta = pretrain_vision_encoder(ENV_IDS[args.task], weights, design=design, n_episodes=args.episodes,
                                       heldout_episodes=args.heldout_episodes, epochs=args.epochs, seed=args.seed,
                                       cache_dir=args.cache_dir, command=command)
        print("\n".join(summary_lines(meta)))
        meta["weights_bytes"] = weights.stat().st_size
        result["entries"][f"{args.task}/{design}"] = meta
        print(f"wrote {weights} ({meta['weights_bytes']} bytes)")
    result["table"] = [row for entry in result["entries"].values() for row in table_rows(entry)]
    result["command"] = "python " + " ".join(sys.argv)
    write_json(result, out)


if __name__ == "__main__":
    main()
