"""U-maze: mujoco-maze v0.2.0's point robot in a U-shaped maze (ETGL thesis 5.1, Table 5.4).

Layout (rows from the top; x = -4 .. 20 and y = 20 .. -4 in steps of 4; B wall, E free,
R start, G goal cell)::

    y=20 : B B B B B B B
    y=16 : B G B E E E B
    y=12 : B E E E E B B
    y= 8 : B B B B E E B
    y= 4 : B B B B E E B
    y= 0 : B R E E E E B
    y=-4 : B B B B B B B

The free region is x, y in [-2, 18]; 17 of its 25 cells are free. The robot starts at (0, 0)
(plus reset noise) and must come within 0.6 of the goal (0, 16) within 500 steps: reward +1 on
the step that reaches it (``terminated``), -0.001 on every other step; ``truncated`` at the
time limit. Observation [x, y, heading, vx, vy, omega] (float32) with achieved goal (x, y) and
desired goal (0, 16): 8 numbers with the goal. Actions (move, turn) in [-1, 1] x [-0.25, 0.25],
clipped to that box.

The model, the kinematic step, the manual wall collision and every deviation from mujoco-maze
v0.2.0 (leaks closed, actions clipped) are described in ``point_robot/``. Navigation can
always be walked back (turn around and drive back), so the env is ``reversible`` (Assumption 1
of the thesis).
"""

from __future__ import annotations

from typing import ClassVar

from etgl_plugins.envs.point_robot.env import PointMazeConfig, PointMazeEnv
from etgl_plugins.envs.point_robot.layout import MazeLayout

LAYOUT = MazeLayout(
    (
        "B B B B B B B",
        "B G B E E E B",
        "B E E E E B B",
        "B B B B E E B",
        "B B B B E E B",
        "B R E E E E B",
        "B B B B B B B",
    )
)
"""The U-maze, top row (y = 20) first."""


class UMazeConfig(PointMazeConfig):
    """Settings of the U-maze."""


class UMaze(PointMazeEnv):
    """U-maze (mujoco-maze point robot): drive around a U-shaped wall from (0, 0) to (0, 16).

    A goal-conditioned Gymnasium env with a perfect model (``get_state``, ``set_state``,
    ``simulate`` on MuJoCo's integration state), reversible moves and coverage data; see the
    module docstring.
    """

    # Coverage (thesis 5.3): visits for a cell to count as visited (Table 5.5).
    coverage_threshold: ClassVar[int] = 250
    coverage_threshold_source: ClassVar[str] = "thesis Table 5.5"

    Config: ClassVar[type[UMazeConfig]] = UMazeConfig
    LAYOUT: ClassVar[MazeLayout] = LAYOUT
    GOAL: ClassVar[tuple[float, float]] = (0.0, 16.0)
    source: ClassVar[str] = "mujoco-maze v0.2.0 PointUMaze layout, rebuilt; leak-free walls"
    reversible: ClassVar[bool] = True
