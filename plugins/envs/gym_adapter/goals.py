"""The inner env's goal functions made to broadcast over leading dimensions: called directly,
through a known rewrite, or row by row, as a probe at construction decides."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from etgl_cli.errors import UserError


def how_called(fn: Any) -> str:
    if not isinstance(fn, Vectorised):
        return "none (never terminates)"
    if not fn.direct:
        return "row loop"
    return "direct" if fn._call is fn.fn else "rewrite"


def never_terminates(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
    """compute_terminated of an env that has none: goals alone never terminate."""
    shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
    return np.zeros(shape, dtype=bool)


GoalFn = Callable[[Any, Any, Any], Any]


def _maze_v4_terminated(base: Any) -> GoalFn:
    """Gymnasium-Robotics ``maze_v4.MazeEnv.compute_terminated``, broadcast over rows."""

    def compute_terminated(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        diff = np.asarray(achieved_goal) - np.asarray(desired_goal)
        if base.continuing_task:
            return np.zeros(diff.shape[:-1], dtype=bool)
        return np.linalg.norm(diff, axis=-1) <= 0.45

    return compute_terminated


def success_terminated(base: Any, name: str) -> Vectorised:
    """compute_terminated as the env's own success test (``end_at_success``)."""
    success = getattr(base, "_is_success", None)
    if not callable(success):
        raise UserError(
            f"env.end_at_success ends an episode where '{name}' ({type(base).__name__}) "
            "judges success on goals, with its _is_success(achieved_goal, desired_goal), which "
            "it does not have. Leave end_at_success at false for this env."
        )

    def terminated(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        achieved, desired = np.broadcast_arrays(np.asarray(achieved_goal), np.asarray(desired_goal))
        return np.asarray(success(achieved, desired)).astype(bool)

    return Vectorised(terminated, np.bool_)


def _robot_env_terminated(base: Any) -> GoalFn:
    """Gymnasium-Robotics ``BaseRobotEnv.compute_terminated`` (Fetch, hands): never, per row."""
    return never_terminates


KNOWN_VECTORISED: dict[str, Callable[[Any], GoalFn]] = {
    "gymnasium_robotics.envs.maze.maze_v4:MazeEnv.compute_terminated": _maze_v4_terminated,
    "gymnasium_robotics.envs.robot_env:BaseRobotEnv.compute_terminated": _robot_env_terminated,
}
"""Broadcasting rewrites of known row-only goal functions (used only if the probe agrees)."""


def known_vectorised(base: Any, name: str) -> GoalFn | None:
    fn = getattr(type(base), name, None)
    key = f"{getattr(fn, '__module__', '')}:{getattr(fn, '__qualname__', '')}"
    make = KNOWN_VECTORISED.get(key)
    return make(base) if make is not None else None


class Vectorised:
    """An inner goal function made to broadcast: called directly, or row by row.

    ``probe`` decides once which: the direct call must give the per-row loop's values and the
    batch's leading shape on ``[2, 3, g]`` and ``[6, g]`` probe batches. Where it does not, a
    known broadcasting rewrite of the same function (``KNOWN_VECTORISED``) is used if it passes
    the same probe; otherwise every call loops over the rows (slower, always right).
    """

    def __init__(self, fn: GoalFn, dtype: type, substitute: GoalFn | None = None) -> None:
        self.fn = fn
        self.dtype = dtype
        self.substitute = substitute
        self.direct = True
        self._call: GoalFn = fn

    def probe(self, goal: np.ndarray, env_name: str, fn_name: str) -> None:
        g = goal.shape[0]
        direction = np.ones(g) / np.sqrt(g)
        distances = np.array([0.0, 0.01, 0.1, 0.3, 0.44, 0.46, 0.6, 1.0, 2.0, 5.0, 0.2, 50.0])
        achieved = goal + distances[:, None] * direction
        desired = np.broadcast_to(goal, achieved.shape).copy()
        try:
            reference = self.loop(achieved, desired, None)
        except Exception as err:
            raise UserError(
                f"Environment '{env_name}': {fn_name}(achieved_goal, desired_goal, info) fails "
                f"on a single goal pair ({type(err).__name__}: {err}); etgl cannot use it."
            ) from None
        for fn in (self.fn, self.substitute):
            if fn is not None and self._agrees(fn, achieved, desired, reference, g):
                self.direct, self._call = True, fn
                return
        self.direct = False

    def _agrees(
        self, fn: GoalFn, achieved: np.ndarray, desired: np.ndarray, reference: np.ndarray, g: int
    ) -> bool:
        cases = (
            (achieved[:6].reshape(2, 3, g), desired[:6].reshape(2, 3, g), reference[:6]),
            (achieved[6:], desired[6:], reference[6:]),
        )
        for a, d, ref in cases:
            try:
                out = np.asarray(fn(a, d, None))
            except Exception:
                return False
            if out.shape != a.shape[:-1]:
                return False
            out = out.astype(self.dtype).reshape(-1)
            if self.dtype is np.bool_:
                if not np.array_equal(out, ref):
                    return False
            elif not np.allclose(out, ref, rtol=1e-6, atol=1e-9, equal_nan=True):
                return False
        return True

    def loop(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        a, d = np.broadcast_arrays(np.asarray(achieved), np.asarray(desired))
        lead = a.shape[:-1]
        rows_a = a.reshape(-1, a.shape[-1])
        rows_d = d.reshape(-1, d.shape[-1])
        per_row = isinstance(info, np.ndarray) and info.shape == lead
        infos = info.reshape(-1) if per_row else None
        fn = self.fn
        out = np.empty(rows_a.shape[0], dtype=self.dtype)
        for i in range(rows_a.shape[0]):
            out[i] = fn(rows_a[i], rows_d[i], infos[i] if infos is not None else info)
        return out.reshape(lead)

    def __call__(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        if self.direct:
            return np.asarray(self._call(achieved, desired, info)).astype(self.dtype, copy=False)
        return self.loop(achieved, desired, info)
