"""The point robot of mujoco-maze v0.2.0 in a maze of 4 x 4 wall blocks: shared machinery.

``UMaze`` (``umaze.py``) and ``PointPush`` (``pointpush.py``) are ``PointMazeEnv`` with a layout,
a goal and, for Point-push, two movable blocks. It is built from the facts in the project's
``spec/environments.md`` (sections 2 to 5); no maze package is used.

- ``layout.py``: a maze drawn as rows of letters, its cells, walls and free cells;
- ``motion.py``: how the robot moves, the kinematic step and the manual wall collision;
- ``mjcf.py``: the MuJoCo model of the robot in a layout;
- ``simulate.py``: the perfect model, states and ``simulate``/``simulate_tree`` of batches
  and trees, one native MuJoCo step for many rows;
- ``env.py``: ``PointMazeEnv``, the Gymnasium env, and its config.

The decisions behind it, with what was measured for them: docs/design-notes.md
("The point robot").
"""
