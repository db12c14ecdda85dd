"""Portable numerics: are a run's numbers the same whatever the kernels, and what does it cost?

Trains the same short run (U-maze, ETGL-DDPG with the perfect model) once per variant, one
after another, each variant in its own process with its environment: native, native with
another CPU's kernels standing in (torch without AVX2/AVX-512, MKL capped at AVX2, OpenBLAS's
Haswell kernels), and ``numerics=portable`` alone and with the same stand-ins on top. Prints
each run's fingerprint (a hash of episodes.csv and the last losses: equal fingerprints are
equal runs) and its CPU time against native's.

    python benchmarks/bench_numerics.py --frames 4000 --warmup 1000
    python benchmarks/bench_numerics.py --frames 30000 --warmup 5000 --cost-only  # the cost
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from etgl_cli.numerics import machine

ETGL = str(Path(sys.executable).with_name("etgl"))
STAND_INS = {
    "": {},
    "+ torch without AVX2/AVX-512": {"ATEN_CPU_CAPABILITY": "default"},
    "+ MKL capped at AVX2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "+ MKL capped at SSE4.2": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
    "+ OpenBLAS Haswell kernels": {"OPENBLAS_CORETYPE": "Haswell"},
    "+ numpy without AVX2/AVX-512": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
}


def run(numerics: str, extra_env: dict[str, str], out: Path, args: argparse.Namespace) -> dict:
    cmd = [ETGL, "train", "--env", "umaze", "--frames", str(args.frames), "--quiet"]
    cmd += ["--set", f"schedule.warmup={args.warmup}", "--eval-every", str(args.frames)]
    cmd += ["--set", f"schedule.checkpoint_every={args.frames}", "--set", f"numerics={numerics}"]
    cmd += ["--seed", str(args.seed), "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k not in extra_env}
    process = subprocess.Popen(
        cmd, env={**env, **extra_env}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _, status, usage = os.wait4(process.pid, 0)
    if status != 0:
        raise SystemExit(f"{cmd} failed: {process.stderr.read().decode()[-2000:]}")
    with (out / "metrics.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    digest = hashlib.sha256((out / "episodes.csv").read_bytes()).hexdigest()[:10]
    return {
        "fingerprint": f"{digest} critic_loss={float(last['critic_loss']):.9f}",
        "cpu_s": usage.ru_utime + usage.ru_stime,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=8000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--cost-only", action="store_true", help="native and portable alone (for a longer run)"
    )
    args = parser.parse_args()
    stand_ins = {"": {}} if args.cost_only else STAND_INS
    print(f"machine: {machine()}; {args.frames} frames, warm-up {args.warmup}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for numerics in ("native", "portable"):
            for i, (label, extra) in enumerate(stand_ins.items()):
                out = Path(tmp) / f"{numerics}-{i}"
                rows.append((f"{numerics} {label}".strip(), run(numerics, extra, out, args)))
    base = rows[0][1]["cpu_s"]
    width = max(len(name) for name, _ in rows)
    for name, r in rows:
        ratio = r["cpu_s"] / base
        print(f"{name:<{width}}  {r['fingerprint']}  CPU {r['cpu_s']:6.1f} s  x{ratio:.2f}")
    portable = {r["fingerprint"] for name, r in rows if name.startswith("portable")}
    native = {r["fingerprint"] for name, r in rows if name.startswith("native")}
    print(
        f"portable: {len(portable)} distinct run(s) over {len(stand_ins)} kernel stand-ins; "
        f"native: {len(native)}"
    )


if __name__ == "__main__":
    main()
