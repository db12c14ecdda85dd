"""A learning claim over seeds and numeric settings: `etgl train` for every seed x setting.

Each setting stands in for another CPU's numerics (torch and MKL choose kernels by instruction
set, so one seed's curve differs between machines):

    native        nothing set: this machine's own kernels
    aten-default  ATEN_CPU_CAPABILITY=default (torch's kernels without AVX2/AVX-512)
    mkl-avx2      MKL_ENABLE_INSTRUCTIONS=AVX2 (MKL's kernels capped at AVX2)

Runs ``--workers`` trials at once (one torch thread each), skips runs already finished (rerun
to finish an interrupted table), then prints and writes ``seeds.csv`` and ``seeds.md`` into
``--out``: final and best eval success, the first evaluation at or above ``--threshold``, wall
and CPU time, and per setting "k of n seeds end at >= threshold".

    python benchmarks/seeds_table.py --config examples/configs/quickstart-umaze.toml \
        --seeds 0..9 --settings native,aten-default,mkl-avx2 --out runs/seeds-main-job
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from etgl_cli.config import load_config_file
from etgl_cli.numerics import machine
from etgl_cli.options import parse_seeds

SETTINGS: dict[str, dict[str, str]] = {
    "native": {},
    "aten-default": {"ATEN_CPU_CAPABILITY": "default"},
    "mkl-avx2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "mkl-sse42": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
}
ETGL = str(Path(sys.executable).with_name("etgl"))


def run_one(run_dir: Path, seed: int, setting: str, args: argparse.Namespace) -> None:
    if (run_dir / "summary.json").exists():
        return
    if run_dir.exists():  # an interrupted run: resume it (same numbers as one never stopped)
        cmd = [ETGL, "train", "--resume", str(run_dir), "--quiet"]
    else:
        cmd = [ETGL, "train", "--config", args.config, "--seed", str(seed), "--quiet"]
        cmd += ["--out", str(run_dir)]
        for setting_text in args.set:
            cmd += ["--set", setting_text]
    env = {**os.environ, **SETTINGS[setting]}
    log = run_dir.parent / f"{run_dir.name}.log"
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as out:
        process = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
        _, _, usage = os.wait4(process.pid, 0)  # the run's own CPU time, whatever the load
    cpu = run_dir.parent / f"{run_dir.name}.cpu_s"
    before = float(cpu.read_text()) if cpu.exists() and "--resume" in cmd else 0.0
    cpu.write_text(f"{before + usage.ru_utime + usage.ru_stime:.1f}\n")  # over its sessions


def final_with_target_actor(run_dir: Path, episodes: int) -> float:
    """The final policy's success with the target actor, from the final checkpoint (for runs
    whose logged evaluations used the online actor; training does not depend on which)."""
    cached = run_dir.parent / f"{run_dir.name}.target_final"
    if cached.exists():
        return float(cached.read_text())
    from etgl_cli.build import build_components
    from etgl_cli.component_state import restore_checkpoint
    from etgl_cli.evaluation import evaluate
    from etgl_cli.runfolder.checkpoints import load_checkpoint
    from etgl_cli.runfolder.run_config import load_run_config

    comps = build_components(load_run_config(run_dir))
    restore_checkpoint(comps, load_checkpoint(run_dir).state)
    success, _ = evaluate(comps, episodes, None, "target")
    cached.write_text(f"{success}\n")
    return success


def read_run(run_dir: Path, threshold: float) -> dict[str, object] | None:
    summary = run_dir / "summary.json"
    if not summary.exists():
        return None
    result = json.loads(summary.read_text())
    with (run_dir / "metrics.csv").open() as f:
        evals = [(int(r["frames"]), float(r["eval_success"])) for r in csv.DictReader(f)]
    first = next((frames for frames, success in evals if success >= threshold), None)
    cpu = run_dir.parent / f"{run_dir.name}.cpu_s"
    schedule = load_config_file(run_dir / "config.toml")["schedule"]
    logged = schedule.get("eval_actor", "online")
    final = result["final_success"]
    if logged == "online":  # the main job's final number is the target actor's
        final = final_with_target_actor(run_dir, int(schedule["eval_episodes"]))
    return {
        "final_success": final,
        "final_online": result["final_success"] if logged == "online" else "",
        "best_success": result["best_success"],
        "first_at_threshold": first if first is not None else "",
        "frames": result["frames"],
        "wall_s": round(result["wall_s"], 1),
        "cpu_s": float(cpu.read_text()) if cpu.exists() else "",
        "fps": round(result["fps"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="examples/configs/quickstart-umaze.toml")
    parser.add_argument("--seeds", default="0..9")
    parser.add_argument("--settings", default="native,aten-default,mkl-avx2")
    parser.add_argument("--set", action="append", default=[], help="dotted.key=value")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threshold", type=float, default=0.8)
    parser.add_argument("--out", default="runs/seeds")
    parser.add_argument("--table-only", action="store_true", help="Only read what has run.")
    args = parser.parse_args()
    seeds, settings = parse_seeds(args.seeds), args.settings.split(",")
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        parser.error(f"unknown setting(s) {unknown}; known: {', '.join(SETTINGS)}")
    out = Path(args.out)
    # seed-major: a table cut short still covers every setting
    jobs = [(out / setting / f"s{seed}", seed, setting) for seed in seeds for setting in settings]
    if not args.table_only:
        with ThreadPoolExecutor(args.workers) as pool:
            list(pool.map(lambda job: run_one(*job, args), jobs))

    rows = []
    for run_dir, seed, setting in sorted(jobs, key=lambda job: (job[2], job[1])):
        found = read_run(run_dir, args.threshold)
        if found is not None:
            rows.append({"setting": setting, "seed": seed, **found})
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        with (out / "seeds.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    lines = [
        f"config {args.config} {' '.join(args.set)}; machine: {machine()}",
        "",
        f"| setting | seed | final | final, online actor | best | first >= {args.threshold} "
        "| frames | wall s | CPU s | fps |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r['setting']} | {r['seed']} | {r['final_success']:.2f} | {r['final_online']} | "
            f"{r['best_success']:.2f} | {r['first_at_threshold']} | {r['frames']} | "
            f"{r['wall_s']} | {r['cpu_s']} | {r['fps']} |"
        )
    lines.append("")
    for setting in settings:
        mine = [r for r in rows if r["setting"] == setting]
        good = sum(r["final_success"] >= args.threshold for r in mine)
        lines.append(f"{setting}: {good} of {len(mine)} seeds end at >= {args.threshold}")
    text = "\n".join(lines)
    (out / "seeds.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
