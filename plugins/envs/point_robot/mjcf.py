"""The MuJoCo model of the point robot in a maze layout (mujoco-maze v0.2.0's point.xml)."""

from __future__ import annotations

from typing import Literal

from etgl_plugins.envs.point_robot.layout import HALF, MazeLayout


def build_mjcf(layout: MazeLayout, blocks: Literal["solid", "original"] | None = None) -> str:
    """The MuJoCo model of the robot in ``layout`` (mujoco-maze v0.2.0's point.xml + maze).

    ``blocks`` says how movable blocks (M cells) collide: "original" with MuJoCo contacts as in
    mujoco-maze, "solid" with none (they are moved kinematically by ``PointPush``).
    """
    movable = layout.centres("M")
    solimp = ' solimp=".995 .995 .01"' if movable else ""
    lines = [
        '<mujoco model="etgl_point_maze">',
        '  <compiler inertiafromgeom="true" angle="degree"/>',
        '  <option timestep="0.02" integrator="RK4"/>',
        "  <default>",
        '    <joint limited="false" armature="0" damping="0"/>',
        '    <geom condim="3" conaffinity="0" margin="0" friction="1 0.5 0.5"'
        f' rgba="0.8 0.6 0.4 1" density="100"{solimp}/>',
        "  </default>",
        "  <worldbody>",
        '    <geom name="floor" pos="0 0 0" size="40 40 40" type="plane" conaffinity="1"'
        ' rgba="0.8 0.9 0.8 1" condim="3"/>',
        '    <body name="torso" pos="0 0 0">',
        '      <geom name="pointbody" type="sphere" size="0.5" pos="0 0 0.5"/>',
        '      <geom name="pointarrow" type="box" size="0.5 0.1 0.1" pos="0.6 0 0.5"/>',
        '      <joint name="ballx" type="slide" axis="1 0 0" pos="0 0 0"/>',
        '      <joint name="bally" type="slide" axis="0 1 0" pos="0 0 0"/>',
        '      <joint name="rot" type="hinge" axis="0 0 1" pos="0 0 0" limited="false"/>',
        "    </body>",
    ]
    h = HALF / 2.0  # wall height 0.5 * scale, centred at half of it: z = 1, half-height 1
    for k, (x, y) in enumerate(layout.walls):
        lines.append(
            f'    <geom name="wall_{k}" pos="{x} {y} {h}" size="{HALF} {HALF} {h}" type="box"'
            ' contype="1" conaffinity="1" rgba="0.4 0.4 0.4 1"/>'
        )
    contact = (
        ' contype="1" conaffinity="1"' if blocks == "original" else ' contype="0" conaffinity="0"'
    )
    for k, (x, y) in enumerate(movable):
        lines += [
            f'    <body name="block_{k + 1}" pos="{x} {y} {h}">',
            f'      <geom name="block_{k + 1}_geom" pos="0 0 0" size="{HALF} {HALF} {h}"'
            f' type="box" mass="0.0002"{contact} rgba="0.9 0.1 0.1 1"/>',
            f'      <joint name="block_{k + 1}_x" type="slide" axis="1 0 0" pos="0 0 0"'
            ' armature="0" damping="0" margin="0.01"/>',
            f'      <joint name="block_{k + 1}_y" type="slide" axis="0 1 0" pos="0 0 0"'
            ' armature="0" damping="0" margin="0.01"/>',
            "    </body>",
        ]
    lines += [
        "  </worldbody>",
        "  <actuator>",
        '    <motor joint="ballx" ctrlrange="-1 1" ctrllimited="true"/>',
        '    <motor joint="rot" ctrlrange="-0.25 0.25" ctrllimited="true"/>',
        "  </actuator>",
        "</mujoco>",
    ]
    return "\n".join(lines)
