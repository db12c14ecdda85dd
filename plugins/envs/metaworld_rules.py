"""What each Meta-World v3 task's ``success`` is judged on, as a rule on goal pairs.

A task's ``evaluate_state`` (Meta-World 3.1.1) sets ``success`` from the distance between one
point and its target ``_target_pos``: the first object's position ``obs[4:7]`` (for faucet-open
with an offset), or for the reach tasks the tool centre ``tcp_center`` (between the fingers,
not in the observation); Euclidean over some axes (one axis: the absolute difference), against
a threshold. ``SUCCESS_RULES`` holds that rule for every task where success is such a distance;
the others (success also needs a grasp, a joint angle or a second point) are in
``UNSUPPORTED`` with what their success depends on. Each rule was read from the task's source
and checked against the task's own flag along its scripted policy (tests/test_metaworld.py);
``MetaWorldTask`` also checks it against ``evaluate_state`` when it is made, for the tasks
whose ``evaluate_state`` reads the point from the observation it is given (``reads_obs``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Point = Literal["object", "tcp"]
OBJECT = slice(4, 7)
"""The first object's position in a flat observation (or in one 18-number frame)."""
PROBE_FACTORS = (0.0, 0.5, 0.98, 1.02, 1.5, 3.0)
"""Distances from the target, in thresholds, at which a rule is checked against the task."""


@dataclass(frozen=True)
class SuccessRule:
    """``success = |(point + offset) - target| over axes <= threshold`` (``<`` if strict)."""

    point: Point
    axes: tuple[int, ...]
    threshold: float
    strict: bool = False
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reads_obs: bool = True  # evaluate_state reads the point from its obs argument
    source: str = ""

    @property
    def text(self) -> str:
        names = "".join("xyz"[a] for a in self.axes)
        op = "<" if self.strict else "<="
        return f"|{self.point} - target| over {names} {op} {self.threshold}"

    def achieved(self, flat: np.ndarray, tcp: np.ndarray | None = None) -> np.ndarray:
        """The judged point, from a flat observation (or one frame), or the tool centre."""
        point = tcp if self.point == "tcp" else flat[OBJECT]
        return np.asarray(point, dtype=np.float64) + np.asarray(self.offset)

    def with_achieved(self, flat: np.ndarray, point: np.ndarray) -> np.ndarray:
        """``flat`` with its object moved so that the judged point is ``point``."""
        out = np.array(flat, dtype=np.float64)
        out[OBJECT] = np.asarray(point) - np.asarray(self.offset)
        return out

    def distance(self, achieved: object, desired: object) -> np.ndarray:
        diff = np.asarray(achieved, dtype=np.float64) - np.asarray(desired, dtype=np.float64)
        picked = diff[..., list(self.axes)]
        return np.sqrt(np.sum(picked * picked, axis=-1))

    def success(self, achieved: object, desired: object) -> np.ndarray:
        d = self.distance(achieved, desired)
        return d < self.threshold if self.strict else d <= self.threshold

    def probe_points(self, target: np.ndarray) -> list[np.ndarray]:
        """Points at ``PROBE_FACTORS`` thresholds from ``target`` along the rule's axes, each
        also moved along the other axes (which the rule says do not count)."""
        along = np.zeros(3)
        along[list(self.axes)] = 1.0 / np.sqrt(len(self.axes))
        across = np.zeros(3)
        others = [a for a in range(3) if a not in self.axes]
        if others:
            across[others] = 0.05
        points = []
        for factor in PROBE_FACTORS:
            for offset in (np.zeros(3), across):
                points.append(target + factor * self.threshold * along + offset)
        return points


SUCCESS_RULES: dict[str, SuccessRule] = {
    "bin-picking-v3": SuccessRule("object", (0, 1, 2), 0.05, source="sawyer_bin_picking_v3.py:107"),
    "box-close-v3": SuccessRule(
        "object", (0, 1, 2), 0.08, strict=True, source="sawyer_box_close_v3.py:83"
    ),
    "button-press-topdown-v3": SuccessRule(
        "object", (2,), 0.024, source="sawyer_button_press_topdown_v3.py:74"
    ),
    "button-press-topdown-wall-v3": SuccessRule(
        "object", (2,), 0.024, source="sawyer_button_press_topdown_wall_v3.py:76"
    ),
    "button-press-v3": SuccessRule("object", (1,), 0.02, source="sawyer_button_press_v3.py:74"),
    "button-press-wall-v3": SuccessRule(
        "object", (1,), 0.03, source="sawyer_button_press_wall_v3.py:76"
    ),
    "coffee-button-v3": SuccessRule("object", (1,), 0.02, source="sawyer_coffee_button_v3.py:80"),
    "coffee-pull-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_coffee_pull_v3.py:77"),
    "coffee-push-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_coffee_push_v3.py:77"),
    "dial-turn-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, reads_obs=False, source="sawyer_dial_turn_v3.py:76"
    ),
    "door-close-v3": SuccessRule("object", (0, 1, 2), 0.08, source="sawyer_door_close_v3.py:112"),
    "door-lock-v3": SuccessRule("object", (2,), 0.02, source="sawyer_door_lock_v3.py:78"),
    "door-open-v3": SuccessRule("object", (0,), 0.08, source="sawyer_door_v3.py:79"),
    "door-unlock-v3": SuccessRule("object", (0,), 0.02, source="sawyer_door_unlock_v3.py:76"),
    "drawer-close-v3": SuccessRule(
        "object", (0, 1, 2), 0.065, source="sawyer_drawer_close_v3.py:81"
    ),
    "drawer-open-v3": SuccessRule("object", (0, 1, 2), 0.03, source="sawyer_drawer_open_v3.py:79"),
    "faucet-close-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_faucet_close_v3.py:77"
    ),
    "faucet-open-v3": SuccessRule(
        "object",
        (0, 1, 2),
        0.07,
        offset=(-0.04, 0.0, 0.03),
        source="sawyer_faucet_open_v3.py:76,133",
    ),
    "hand-insert-v3": SuccessRule("object", (0, 1, 2), 0.05, source="sawyer_hand_insert_v3.py:84"),
    "handle-press-side-v3": SuccessRule(
        "object", (2,), 0.02, reads_obs=False, source="sawyer_handle_press_side_v3.py:91"
    ),
    "handle-press-v3": SuccessRule(
        "object", (2,), 0.02, reads_obs=False, source="sawyer_handle_press_v3.py:78"
    ),
    "handle-pull-side-v3": SuccessRule(
        "object", (0, 1, 2), 0.08, source="sawyer_handle_pull_side_v3.py:79"
    ),
    "handle-pull-v3": SuccessRule("object", (2,), 0.05, source="sawyer_handle_pull_v3.py:78"),
    "peg-unplug-side-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_peg_unplug_side_v3.py:75"
    ),
    "pick-out-of-hole-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_pick_out_of_hole_v3.py:79"
    ),
    "pick-place-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_pick_place_v3.py:98"),
    "pick-place-wall-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_pick_place_wall_v3.py:98"
    ),
    "plate-slide-back-side-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_plate_slide_back_side_v3.py:93"
    ),
    "plate-slide-back-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_plate_slide_back_v3.py:78"
    ),
    "plate-slide-side-v3": SuccessRule(
        "object", (0, 1, 2), 0.07, source="sawyer_plate_slide_side_v3.py:78"
    ),
    "plate-slide-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_plate_slide_v3.py:80"),
    "push-back-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_push_back_v3.py:82"),
    "push-v3": SuccessRule("object", (0, 1, 2), 0.05, source="sawyer_push_v3.py:101"),
    "push-wall-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_push_wall_v3.py:102"),
    "reach-v3": SuccessRule(
        "tcp", (0, 1, 2), 0.05, reads_obs=False, source="sawyer_reach_v3.py:86"
    ),
    "reach-wall-v3": SuccessRule(
        "tcp", (0, 1, 2), 0.05, reads_obs=False, source="sawyer_reach_wall_v3.py:88"
    ),
    "shelf-place-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_shelf_place_v3.py:81"),
    "soccer-v3": SuccessRule("object", (0, 1, 2), 0.07, source="sawyer_soccer_v3.py:82"),
    "sweep-into-v3": SuccessRule("object", (0, 1), 0.05, source="sawyer_sweep_into_goal_v3.py:84"),
    "sweep-v3": SuccessRule("object", (0, 1, 2), 0.05, source="sawyer_sweep_v3.py:83"),
    "window-close-v3": SuccessRule(
        "object", (0,), 0.05, reads_obs=False, source="sawyer_window_close_v3.py:96"
    ),
    "window-open-v3": SuccessRule(
        "object", (0,), 0.05, reads_obs=False, source="sawyer_window_open_v3.py:92"
    ),
}
"""Meta-World 3.1.1's v3 tasks whose success is a distance; sources in metaworld/envs/."""

UNSUPPORTED: dict[str, str] = {
    "assembly-v3": (
        "success needs the nut centre (site RoundNut, not in the observation) within 0.02 of "
        "the peg in x-y and below its top (sawyer_assembly_peg_v3.py:160-164)"
    ),
    "basketball-v3": (
        "success is a z-scaled distance to the target with its height replaced by 0.3, not to"
        " the target itself (sawyer_basketball_v3.py:87,148-156)"
    ),
    "disassemble-v3": (
        "success is a one-sided height test (the nut above the target's height), not a "
        "distance (sawyer_disassemble_peg_v3.py:84,215)"
    ),
    "hammer-v3": (
        "success is the nail's slide joint past 0.09, whatever the target (sawyer_hammer_v3.py:204)"
    ),
    "lever-pull-v3": (
        "success is the lever's joint angle within pi/24 of pi/2, whatever the target "
        "(sawyer_lever_pull_v3.py:92,165-168)"
    ),
    "peg-insert-side-v3": (
        "success needs the peg's head (site pegHead, not in the observation) within a scaled "
        "distance of the target (sawyer_peg_insertion_side_v3.py:115,171-177)"
    ),
    "stick-pull-v3": (
        "success also needs the stick inserted in the thermos handle (site stick_end), beside"
        " the handle's distance to the target (sawyer_stick_pull_v3.py:84-87,187-194)"
    ),
    "stick-push-v3": (
        "success also needs the stick grasped (pad contact forces), beside the thermos's "
        "distance to the target (sawyer_stick_push_v3.py:82-91)"
    ),
}
"""The other v3 tasks, with what their success depends on."""
