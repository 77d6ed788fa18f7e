"""Same seed, separate processes: does an insertion training run give the same weights?

    python scripts/insertion/determinism_check.py [--env embodied_envs/RJ45InsertionState-v0] \\
        [--steps 3000] [--seed 0] [--out results/insertion_determinism/RJ45InsertionState-v0.json]

Trains ResidualSAC with ``embodied train`` (the path a sweep cell takes) once per variant, each in
its own process with one torch thread, and compares every run with the first: the largest
absolute difference of any policy parameter and whether the episode returns in ``monitor.csv``
are equal. The variants are

- ``default``: the machine as it is;
- ``default_again``: the same command again (a process-to-process check);
- ``onednn_avx2``: ``ONEDNN_MAX_CPU_ISA=AVX2``, the kernels oneDNN runs on a CPU without AVX-512;
- ``mkl_avx2``: ``MKL_ENABLE_INSTRUCTIONS=AVX2``, the same for MKL;
- ``aten_avx2``: ``ATEN_CPU_CAPABILITY=avx2``, the same for torch's own vectorised code.

Where ``default_again`` matches and ``onednn_avx2`` does not, a run is reproducible on one kind of
CPU but not across CPU generations: a cell trained on another host is a second sample. Prints the
table and writes the JSON (the CPU's model and vector flags, the commands, the comparisons).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from embodied_algos.sweep.cell import cpu_model, cpu_simd

VARIANTS: dict[str, dict[str, str]] = {
    "default": {},
    "default_again": {},
    "onednn_avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "mkl_avx2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "aten_avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
}


def _train(env_id: str, steps: int, seed: int, folder: Path, extra_env: dict[str, str]) -> tuple[list[str], float]:
    """One ``embodied train`` run in a fresh process; its argv and wall seconds."""
    argv = ["embodied", "train", "--algo", "residual_sac", "--env", env_id, "-n", str(steps),
            "--seed", str(seed), "-f", str(folder)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", **extra_env}
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return argv, time.perf_counter() - t0


def _run_files(folder: Path) -> tuple[Path, Path]:
    """The final model zip and the monitor file of the one run under ``folder``."""
    run_dirs = sorted(folder.glob("residual_sac/*_1"))
    if len(run_dirs) != 1:
        raise SystemExit(f"expected one run folder under {folder}, found {run_dirs}")
    run = run_dirs[0]
    models = [p for p in run.glob("*.zip") if p.name != "best_model.zip"]
    return models[0], run / "0.monitor.csv"


def _policy_params(model_zip: Path) -> dict:
    import torch

    with zipfile.ZipFile(model_zip) as z:
        return torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu")


def _episode_returns(monitor: Path) -> list[str]:
    """The ``r,l`` columns of every episode (the header line holds a wall-clock start time)."""
    lines = monitor.read_text().splitlines()[2:]
    return [",".join(line.split(",")[:2]) for line in lines]


def _first_difference(a: list[str], b: list[str]) -> int | None:
    """Index of the first episode whose return differs (``None``: all equal)."""
    for k, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return k
    return None if len(a) == len(b) else min(len(a), len(b))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="embodied_envs/RJ45InsertionState-v0")
    parser.add_argument("--steps", type=int, default=3000, help="training steps per run (learning starts at 1,000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON path (default results/insertion_determinism/<EnvName>.json)")
    args = parser.parse_args(argv)
    out = args.out or Path("results/insertion_determinism") / f"{args.env.split('/')[-1]}.json"

    runs: dict[str, dict] = {}
    reference: tuple[dict, list[str]] | None = None
    with tempfile.TemporaryDirectory(prefix="determinism_") as tmp:
        for name, extra_env in VARIANTS.items():
            print(f"training {name} ({args.steps} steps, {extra_env or 'machine defaults'}) ...", flush=True)
            command, seconds = _train(args.env, args.steps, args.seed, Path(tmp) / name, extra_env)
            model_zip, monitor = _run_files(Path(tmp) / name)
            params, returns = _policy_params(model_zip), _episode_returns(monitor)
            if reference is None:
                reference = (params, returns)
            ref_params, ref_returns = reference
            max_diff = max(float((params[k].float() - ref_params[k].float()).abs().max()) for k in ref_params)
            runs[name] = {"env_overrides": extra_env, "command": " ".join(command), "wall_s": round(seconds, 1),
                          "episodes": len(returns), "max_abs_param_diff_vs_default": max_diff,
                          "same_episode_returns_as_default": returns == ref_returns,
                          "first_different_episode": _first_difference(returns, ref_returns)}  # fmt: skip

    result = {"env": args.env, "steps": args.steps, "seed": args.seed, "cpu": cpu_model(), "cpu_simd": cpu_simd(),
              "torch_threads": 1, "runs": runs}  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\n{args.env}, seed {args.seed}, {args.steps} steps, on {result['cpu']} ({' '.join(result['cpu_simd'])})")
    print(f"{'variant':<15} {'max |param diff|':>17} {'same returns':>13} {'first diff ep':>14} {'wall s':>7}")
    for name, run in runs.items():
        print(f"{name:<15} {run['max_abs_param_diff_vs_default']:>17.3g} "
              f"{str(run['same_episode_returns_as_default']):>13} {str(run['first_different_episode']):>14} "
              f"{run['wall_s']:>7.1f}")  # fmt: skip
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
