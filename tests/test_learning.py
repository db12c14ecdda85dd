"""Learning regression: ETGL-DDPG must still find and learn the goal, over seeds, on any CPU.

A seed's trajectory depends on the CPU's numerics, so this test never rests on one seed: it
trains ``SEEDS`` (tests/learning_probe.py: U-maze, the main job paused at 300k of its 600k
frames), two at a time and beside the rest of the suite (started at collection), and asks
- of every seed, what does not depend on the greedy policy: exploration reached the goal,
  D_e kept the successful episodes, and the critic fits their longest-return targets;
- and of at least one seed, that the greedy policy reached the goal in some evaluation by
  then (a saturated actor, the failure this test guards against, read 0.0 at every
  evaluation on every seed). One seed is not enough: on an AMD EPYC (AVX2) the main job's
  seed 8 first reached the goal at 325k frames, then learned to 1.0.
An explorer that stops reaching the goal, a buffer that drops successes or a return estimator
that stops propagating them fails the first; an update that stops learning, the second.
The thresholds and the rule were sized from the per-seed rates measured over seeds, CPUs and
numeric settings (benchmarks/learning_test_reliability.py; the numbers are in
docs/reproducing.md).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import learning_probe
import pytest

REACHED = 0.05  # one evaluation episode of 20: the greedy policy reached the goal at all
# Which seeds a check must hold on: every one, or at least one (see the module docstring).
RULES = {"explored": "every", "kept": "every", "critic_fits": "every", "reached": "any"}


def per_seed_checks(r: dict[str, Any]) -> dict[str, bool]:
    """The checks of one seed (those its record has: run folders carry no critic fit)."""
    checks = {
        "explored": r["explore_successes"] >= 50,
        "kept": r["de_episodes"] >= 20,
        "reached": r["best_success"] >= REACHED,
    }
    if "critic_r2" in r:
        checks["critic_fits"] = r["critic_r2"] >= 0.25  # measured 0.60 and 0.70 (seeds 0, 1)
    return checks


@pytest.mark.slow
def test_etgl_ddpg_learns_umaze_on_most_seeds():
    results = learning_probe.results()  # started at collection (conftest.py), beside the rest
    if os.environ.get("ETGL_LEARNING_RESULTS"):  # keep the per-seed numbers (docs quote them)
        Path(os.environ["ETGL_LEARNING_RESULTS"]).write_text(json.dumps(results, indent=1))
    for r in results:  # the run folder's count, which the reliability script reads, is D_e's
        assert r["de_episodes"] == r["de_episodes_in_buffer"], r
    checks = {r["seed"]: per_seed_checks(r) for r in results}
    for name, rule in RULES.items():
        failed = [(r["seed"], r) for r in results if not checks[r["seed"]][name]]
        if rule == "every":
            assert not failed, f"{name} failed on seeds {failed}"
        else:
            assert len(failed) < len(results), f"{name} failed on every seed: {failed}"
