"""The learning test's false-failure rate, measured over seeds and numeric settings.

The test (tests/test_learning.py) trains the main job to 300k frames on a few seeds and applies
per-seed checks, some on every seed, the greedy policy's on at least one (its RULES). Its
per-seed outcomes are read here from
- the main job's own run folders (``--runs``: e.g. the folder of benchmarks/seeds_table.py,
  every seed x numeric setting): the checks read from the CSV files (best evaluation by 300k
  frames, exploration successes, D_e's episodes) are exactly the test's, since the test runs
  the same schedule paused at 300k;
- and probes run here (``--probe-seeds``, tests/learning_probe.py), which also measure the
  critic's fit to D_e's Monte-Carlo returns.
Then, from the pooled per-seed rates at the lower ends of their 95% Wilson intervals: a
bound on the chance that the test fails with learning intact.

    python benchmarks/learning_test_reliability.py --runs runs/seeds-main-job \
        --probe-seeds 0..3 --out runs/learning-reliability
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from learning_probe import SEEDS, STOP_AT, csv_checks, probe, probe_config
from seeds_table import SETTINGS
from test_learning import RULES, per_seed_checks

from etgl_cli.config import load_config_file
from etgl_cli.numerics import machine
from etgl_cli.options import parse_seeds


def wilson_low(successes: int, n: int, z: float = 1.96) -> float:
    if n == 0:
        return 0.0
    p = successes / n
    centre = p + z * z / (2 * n)
    margin = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - margin) / (1 + z * z / n)


def _same_training(data: dict) -> bool:
    """The probe's trial but for the seed and how evaluations are made (and checkpoints)."""
    from etgl_cli.config import RunConfig, trial_identity
    from etgl_cli.config.identity import RECORDING, SEED

    apart = SEED | RECORDING | {"schedule.eval_actor"}
    mine = RunConfig.model_validate(data)
    return trial_identity(mine, apart) == trial_identity(probe_config(0), apart)


def from_runs(root: Path, any_actor: bool) -> list[dict]:
    rows = []
    wanted = probe_config(0).schedule.eval_actor
    for config in sorted(root.glob("**/s*/config.toml")):
        run_dir = config.parent
        lines = (run_dir / "episodes.csv").read_text().splitlines()[1:]
        if not lines or int(lines[-1].split(",")[1]) < STOP_AT:
            continue  # not that far yet
        data = load_config_file(config)
        actor = data["schedule"].get("eval_actor", "online")
        if actor != wanted and not any_actor:
            continue  # its evaluations were of the other actor: not the test's criterion
        if not _same_training(data):
            continue  # another config (e.g. before the actor penalty): not the test's runs
        capacity = data["buffer"]["e_capacity"]
        episodes = data["schedule"]["eval_episodes"]
        source = f"{run_dir} ({actor} actor, {episodes} episodes)"
        setting = run_dir.parent.name if run_dir.parent.name in SETTINGS else "native"
        key = (setting, int(data.get("seed", 0)))
        rows.append({"source": source, "key": key, **csv_checks(run_dir, STOP_AT, capacity)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, help="A folder of main-job runs (setting/sN/).")
    parser.add_argument("--probe-seeds", default="", help="Seeds to probe here, e.g. 0..3.")
    parser.add_argument(
        "--any-actor",
        action="store_true",
        help="Also count runs whose evaluations used the other actor (said per run).",
    )
    parser.add_argument(
        "--probe-results",
        type=Path,
        action="append",
        default=[],
        help="SETTING=FILE: a JSON list of probe results (ETGL_LEARNING_RESULTS) made under "
        "that numeric setting, e.g. aten-default=/tmp/learning.json (repeatable).",
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/learning-reliability"))
    args = parser.parse_args()
    rows = from_runs(args.runs, args.any_actor) if args.runs else []
    for item in args.probe_results:
        setting, _, path = str(item).rpartition("=")
        setting = setting or "native"
        for r in json.loads(Path(path).read_text()):
            rows.append(
                {"source": f"{path} s{r['seed']} ({setting})", "key": (setting, r["seed"]), **r}
            )
    seeds = parse_seeds(args.probe_seeds) if args.probe_seeds else []
    done = args.out / "probes.jsonl"
    have = {}
    if done.exists():
        have = {r["seed"]: r for r in map(json.loads, done.read_text().splitlines())}
    todo = [s for s in seeds if s not in have]
    if todo:
        args.out.mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
            dirs = [str(args.out / f"s{s}") for s in todo]
            for result in pool.map(probe, todo, dirs):
                have[result["seed"]] = result
                with done.open("a") as f:
                    f.write(json.dumps(result) + "\n")
    probes = [{"source": f"probe s{s}", "key": ("native", s), **have[s]} for s in seeds]
    rows += probes
    # One trajectory per (numeric setting, seed): runs that differ only in how they were
    # evaluated trained identically, so they are one draw, not several.
    draws: dict[tuple, dict] = {}
    for r in rows:
        draws.setdefault(r["key"], {}).update(r)
    print(f"{len(rows)} runs, {len(draws)} distinct trajectories (setting, seed)")
    rows = list(draws.values())

    print(f"machine: {machine()}")
    for r in rows:
        checks = per_seed_checks(r)
        print(
            f"  {r['source']}: "
            + ", ".join(f"{k}={'ok' if v else 'FAIL'}" for k, v in checks.items())
        )
    names = sorted({k for r in rows for k in per_seed_checks(r)})
    rates = {}
    for name in names:
        measured = [per_seed_checks(r)[name] for r in rows if name in per_seed_checks(r)]
        rates[name] = (sum(measured), len(measured))
        print(f"{name}: {sum(measured)} of {len(measured)}")
    p_pass_all = 1.0
    for name in names:  # as the test applies them: on every seed, or on at least one
        ok, n = rates[name]
        low = wilson_low(ok, n)
        every = RULES[name] == "every"
        passes = low ** len(SEEDS) if every else 1 - (1 - low) ** len(SEEDS)
        p_pass_all *= passes
        which = "one of" if every else "all"
        print(
            f"{name}: {ok} of {n}; per-seed rate at its 95% Wilson lower bound {low:.3f}: "
            f"P(it fails on {which} {len(SEEDS)} seeds) <= {1 - passes:.4f}"
        )
    print(
        f"the test fails with learning intact with probability <= {1 - p_pass_all:.4f} "
        "(checks taken as independent, each at its lower bound)"
    )


if __name__ == "__main__":
    main()
