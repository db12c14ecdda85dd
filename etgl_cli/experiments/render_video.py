"""The process ``etgl evaluate --video-view env`` renders in (``python -m`` this module):
``MUJOCO_GL`` was set in its environment before MuJoCo was imported (``video.py``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from etgl_cli.api import load
from etgl_cli.video import NO_GL, greedy_episodes, subsample, write_video


def render(job: dict[str, Any]) -> int:
    """In the rendering process (``MUJOCO_GL`` set before MuJoCo was imported)."""

    agent = load(job["run"], actor=job["actor"], checkpoint=job["checkpoint"])
    env = agent.make_env(render_mode="rgb_array")
    render = env.unwrapped.render_rgb
    try:
        env.reset(seed=job["seed"])
        render(480, 480)
    except Exception as err:  # GL missing or broken: say so in words the parent knows
        print(f"{NO_GL}: {type(err).__name__}: {str(err).strip().splitlines()[0]}")
        return 3
    tracks = greedy_episodes(agent, env, job["episodes"], job["seed"], lambda e: render(480, 480))
    frames = [f for track in tracks for f in track["frames"]]
    write_video(Path(job["path"]), [frames[i] for i in subsample(len(frames))])
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(render(json.loads(sys.argv[1])))
