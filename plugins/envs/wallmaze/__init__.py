"""Wall-maze: Trott et al.'s (2019) 10 x 10 "square_large" maze, rebuilt without its leaks.

Geometry. Unit cells are centred on the integer points (x, y), x, y in {0..9}; the maze spans
[-0.5, 9.5]^2. Walls are unit segments on the half-integer cell borders (121 of them, border
included; the maze is a perfect maze, a spanning tree of the 100 cells). The layout is
``LAYOUT`` (``layout.py``), a copy of the project's ``spec/wallmaze.txt``.

- ``layout.py``: the maze as drawn (``LAYOUT``), parsed into wall tables, and the walls the
  s1 variant opens;
- ``dynamics.py``: the move of a point with sliding along walls (how, and where it deviates
  from the original);
- ``env.py``: ``WallMaze`` and its variants, the Gymnasium env (the task, the rewards) with
  its model access.

Variants: ``WallMazeS1`` removes 11 interior walls (shortest path 18 moves), ``WallMazeS2``
starts at (6, 3), 9 cell moves from the goal.
"""
