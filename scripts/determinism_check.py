"""Same seed, separate processes: does a training run give the same weights?

    python scripts/determinism_check.py --algo residual_sac [--env embodied_envs/RJ45InsertionState-v0] \\
        [--steps 3000] [--seed 0] [--out results/determinism/RJ45InsertionState-v0.json]
    python scripts/determinism_check.py --algo edpf_bdr [--env embodied_envs/DeckSwarm-v0] [--steps 4096]
    python scripts/determinism_check.py --algo edpf_bdr --variants default,default_again   # a subset

Trains with ``embodied train`` (the path a sweep cell takes) once per variant, each in its own
process with one torch thread, and compares every run with the first: the largest absolute
difference of any policy parameter, and whether the logged episodes are equal (ResidualSAC: the
returns and lengths in ``monitor.csv``; EDPF-BDR: every column of ``progress.csv`` but the wall
time). The variants are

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

from embodied_algos.api import find_run_dir
from embodied_algos.residual_sac.runs import model_path
from embodied_algos.sweep.cell import cpu_model, cpu_simd

VARIANTS: dict[str, dict[str, str]] = {
    "default": {},
    "default_again": {},
    "onednn_avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "mkl_avx2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "aten_avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
}
#: algorithm -> (default env, default steps)
DEFAULTS = {"residual_sac": ("embodied_envs/RJ45InsertionState-v0", 3000),
            "edpf_bdr": ("embodied_envs/DeckSwarm-v0", 4096)}  # fmt: skip


def _train(algo: str, env_id: str, steps: int, seed: int, folder: Path,
           extra_env: dict[str, str]) -> tuple[list[str], float]:  # fmt: skip
    """One ``embodied train`` run in a fresh process; its argv and wall seconds."""
    argv = ["embodied", "train", "--algo", algo, "--env", env_id, "-n", str(steps), "--seed", str(seed),
            "-f", str(folder)]  # fmt: skip
    if algo == "edpf_bdr":
        argv.append("--no-progress")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", **extra_env}
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return argv, time.perf_counter() - t0


def _sac_outcome(run: Path) -> tuple[dict, list[str]]:
    """Final policy parameters and the ``r,l`` of every episode (the header holds a start time)."""
    import torch

    with zipfile.ZipFile(model_path(run, "last")) as z:
        params = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu")
    lines = (run / "0.monitor.csv").read_text().splitlines()[2:]
    return params, [",".join(line.split(",")[:2]) for line in lines]


def _edpf_outcome(run: Path) -> tuple[dict, list[str]]:
    """Final agent parameters and every ``progress.csv`` row without its wall time."""
    from embodied_algos.edpf_bdr.trainer import CHECKPOINT, read_checkpoint

    params = read_checkpoint(run / CHECKPOINT)["agent"]
    header, *rows = (run / "progress.csv").read_text().splitlines()
    time_column = header.split(",").index("time_s")
    # a row can be shorter than the header (columns logged only on some iterations)
    return params, [",".join(c for i, c in enumerate(row.split(",")) if i != time_column) for row in rows]


def _first_difference(a: list[str], b: list[str]) -> int | None:
    """Index of the first logged row that differs (``None``: all equal)."""
    for k, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return k
    return None if len(a) == len(b) else min(len(a), len(b))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=sorted(DEFAULTS), default="residual_sac")
    parser.add_argument("--env", default=None, help="default: RJ45InsertionState-v0 / DeckSwarm-v0")
    parser.add_argument("--steps", type=int, default=None,
                        help="training steps (frames) per run; default 3000 (learning starts at 1,000) / 4096")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="JSON path (default results/determinism/<EnvName>.json)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated, the first is the reference (default: all of {', '.join(VARIANTS)})")
    args = parser.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown or not variants:
        parser.error(f"--variants {args.variants!r}: unknown {unknown}; allowed: {', '.join(VARIANTS)}")
    env_id, steps = args.env or DEFAULTS[args.algo][0], args.steps or DEFAULTS[args.algo][1]
    out = args.out or Path("results/determinism") / f"{env_id.split('/')[-1]}.json"
    outcome = _sac_outcome if args.algo == "residual_sac" else _edpf_outcome

    runs: dict[str, dict] = {}
    reference: tuple[dict, list[str]] | None = None
    with tempfile.TemporaryDirectory(prefix="determinism_") as tmp:
        for name in variants:
            extra_env = VARIANTS[name]
            print(f"training {name} ({steps} steps, {extra_env or 'machine defaults'}) ...", flush=True)
            command, seconds = _train(args.algo, env_id, steps, args.seed, Path(tmp) / name, extra_env)
            params, logged = outcome(find_run_dir(Path(tmp) / name, args.algo))
            if reference is None:
                reference = (params, logged)
            ref_params, ref_logged = reference
            max_diff = max(float((params[k].float() - ref_params[k].float()).abs().max()) for k in ref_params)
            runs[name] = {"env_overrides": extra_env, "command": " ".join(command), "wall_s": round(seconds, 1),
                          "episodes": len(logged), "max_abs_param_diff_vs_default": max_diff,
                          "same_log_as_default": logged == ref_logged,
                          "first_different_row": _first_difference(logged, ref_logged)}  # fmt: skip

    result = {"algo": args.algo, "env": env_id, "steps": steps, "seed": args.seed, "cpu": cpu_model(),
              "cpu_simd": cpu_simd(), "torch_threads": 1, "runs": runs}  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\n{args.algo} on {env_id}, seed {args.seed}, {steps} steps, on {result['cpu']} ({' '.join(result['cpu_simd'])})")
    print(f"{'variant':<15} {'max |param diff|':>17} {'same log':>9} {'first diff':>11} {'wall s':>7}")
    for name, run in runs.items():
        print(f"{name:<15} {run['max_abs_param_diff_vs_default']:>17.3g} "
              f"{str(run['same_log_as_default']):>9} {str(run['first_different_row']):>11} "
              f"{run['wall_s']:>7.1f}")  # fmt: skip
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
