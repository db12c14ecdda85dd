"""Shared test helpers."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from etgl_cli.storage import Episode

# The commands etgl prints name it `etgl` where the etgl on PATH is this venv's
# (wording.etgl_program): the tests see that, however pytest was started.
os.environ["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"

LEARNING_TEST = "test_learning.py::test_etgl_ddpg_learns_umaze_on_most_seeds"


def pytest_collection_modifyitems(session, config, items):
    """The learning test last: it waits for its probes, and every test before it runs beside
    them (after it, a test would run with the probes' core idle)."""
    items.sort(key=lambda item: item.nodeid.endswith(LEARNING_TEST))


def pytest_collection_finish(session):
    """The learning test's probes take minutes: start them as soon as it is known to run
    (after -k and -m have deselected what they deselect)."""
    if any(item.nodeid.endswith(LEARNING_TEST) for item in session.items):
        import learning_probe

        learning_probe.start_in_background()


def pytest_sessionfinish(session, exitstatus):
    import sys

    if "learning_probe" in sys.modules:
        sys.modules["learning_probe"].stop_background()


_OFFSCREEN: list[str | None] = []

RENDER_PROBE = """
import mujoco
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=".1"/></worldbody></mujoco>')
mujoco.Renderer(model, 8, 8).render()
"""


def offscreen_gl_missing() -> str | None:
    """Why MuJoCo cannot render offscreen on this machine (None: it can), found by rendering
    one frame in a process of its own with the backend ``etgl evaluate --video`` would pick:
    a GL library can be present and still not render (no driver)."""
    if not _OFFSCREEN:
        import os
        import subprocess
        import sys

        from etgl_cli.video import gl_backend

        backend = gl_backend()
        if backend is None:
            _OFFSCREEN.append("no EGL or OSMesa library (Debian: libegl1 + libegl-mesa0)")
        else:
            env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
            done = subprocess.run(
                [sys.executable, "-c", RENDER_PROBE], env=env, capture_output=True, text=True
            )
            last = (done.stderr.strip().splitlines() or [""])[-1]
            _OFFSCREEN.append(None if done.returncode == 0 else f"MUJOCO_GL={backend}: {last}")
    return _OFFSCREEN[0]


def make_episode(rewards, obs_start=0.0, success=False, goal=(9.0, 9.0), truncated=None):
    """A tiny episode with observation = step index (+ obs_start), as in SB3's n-step test."""
    rewards = np.asarray(rewards, np.float32)
    n = len(rewards)
    idx = np.arange(n, dtype=np.float32) + obs_start
    obs = np.stack([idx, idx], axis=1)
    nxt = obs + 1
    terminated = np.zeros(n, bool)
    terminated[-1] = success
    return Episode(
        obs=obs,
        achieved=obs.copy(),
        desired=np.tile(np.asarray(goal, np.float32), (n, 1)),
        action=np.zeros((n, 2), np.float32),
        reward=rewards,
        next_obs=nxt,
        next_achieved=nxt.copy(),
        terminated=terminated,
        truncated=(not success) if truncated is None else truncated,
        success=success,
    )


def context_for(seed: int = 0, **overrides):
    """A minimal build context for run seed ``seed``: 2-D obs, 2-D goal, 2-D action, horizon
    10 (``overrides`` replace any of its fields)."""
    from etgl_cli.seeding import component_rng, component_seed

    fields = {
        "obs_dim": 2,
        "goal_dim": 2,
        "act_dim": 2,
        "horizon": 10,
        "gamma": 0.9,
        "action_low": np.array([-1, -1], np.float32),
        "action_high": np.array([1, 1], np.float32),
        "rng": lambda name: component_rng(seed, name),
        "seed_for": lambda name: component_seed(seed, name),
        "goal_fns": None,
        "reward_bonus": None,
        "total_frames": 1000,
        "capabilities": frozenset(),
    }
    return SimpleNamespace(**{**fields, **overrides})


@pytest.fixture
def ctx():
    """The context of run seed 0 (``context_for``)."""
    return context_for(0)
