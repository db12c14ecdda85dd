"""Built-in environments: Wall-maze (and its s1/s2 variants), U-maze and Point-push.

Importing this package registers them as Gymnasium ids too, lazily (the MuJoCo modules load
only when made)::

    import gymnasium as gym
    env = gym.make("etgl_plugins.envs:etgl/WallMaze-v0")
"""

from __future__ import annotations

import gymnasium

GYMNASIUM_IDS: dict[str, str] = {
    "etgl/WallMaze-v0": "etgl_plugins.envs.wallmaze.env:WallMaze",
    "etgl/WallMazeS1-v0": "etgl_plugins.envs.wallmaze.env:WallMazeS1",
    "etgl/WallMazeS2-v0": "etgl_plugins.envs.wallmaze.env:WallMazeS2",
    "etgl/UMaze-v0": "etgl_plugins.envs.umaze:UMaze",
    "etgl/PointPush-v0": "etgl_plugins.envs.pointpush:PointPush",
}


def register_gymnasium_ids() -> None:
    for env_id, entry_point in GYMNASIUM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


register_gymnasium_ids()
