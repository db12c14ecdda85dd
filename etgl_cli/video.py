"""`etgl evaluate --video`: the agent's greedy episodes as a GIF or MP4.

Two views. ``env``: the env's own renderer (an env that has ``render_rgb(width, height)``: the
built-in MuJoCo envs, through MuJoCo's offscreen renderer). MuJoCo picks its OpenGL backend
when it is imported, so these frames are rendered in a child process whose ``MUJOCO_GL`` is
set first (the user's, else EGL or OSMesa, whichever library is found). ``layout``: the env's
layout drawn with matplotlib (``plot_layout``), the path so far and the goal; no GL needed.
"""

from __future__ import annotations

import ctypes.util
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError

VIDEO_FORMATS = (".gif", ".mp4")
VIEWS = ("auto", "env", "layout")
MAX_VIDEO_FRAMES = 240  # frames per video (long episodes are subsampled evenly)
FPS = 16
GL_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))  # MUJOCO_GL value, library to look for
NO_GL = "etgl-video: no offscreen OpenGL"  # the child's first words when it cannot render


def check_video_path(path: Path) -> None:
    """A suffix etgl writes, and for MP4 the packages that write it."""
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise UserError(
            f"--video '{path}': etgl writes {' and '.join(VIDEO_FORMATS)} videos; give a file "
            "name ending in one of them."
        )
    if suffix == ".mp4" and mp4_writer_missing():
        raise UserError(
            f"--video '{path}': MP4 needs imageio and imageio-ffmpeg, which are not "
            "installed: pip install -e '.[video]' (or pip install imageio imageio-ffmpeg), "
            "or write a .gif."
        )


def mp4_writer_missing() -> bool:
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return True
    return False


def gl_backend() -> str | None:
    """The ``MUJOCO_GL`` a rendering process should get: the user's, else the first offscreen
    backend whose library is on this machine, else None."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend, library in GL_BACKENDS:
        if ctypes.util.find_library(library):
            return backend
    return None


class NoOffscreenGL(UserError):
    """MuJoCo (or a gym env's renderer) cannot render offscreen on this machine."""


def no_gl_error(detail: str) -> UserError:
    return NoOffscreenGL(
        f"MuJoCo cannot render offscreen on this machine ({detail}). Install an OpenGL "
        "backend: Debian's libegl1 (EGL; with Mesa's libegl-mesa0 it renders without a GPU) "
        "or libosmesa6 (OSMesa, software), and set MUJOCO_GL=egl or osmesa if etgl does not "
        "find it; or draw the video over the env's layout with --video-view layout (no GL)."
    )


def prepare_gl() -> str | None:
    """Choose ``MUJOCO_GL`` for this process before MuJoCo is imported (``etgl train
    --video-every``), so the MuJoCo envs render their videos themselves."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        backend = gl_backend()
        if backend is not None:
            os.environ["MUJOCO_GL"] = backend
    return os.environ.get("MUJOCO_GL")


def in_process_view(env: Any) -> str | None:
    """The view a training process can record: the env's own renderer where MuJoCo was
    imported with an offscreen backend, else its layout, else None."""
    base = env.unwrapped
    if callable(getattr(base, "render_rgb", None)) and os.environ.get("MUJOCO_GL"):
        return "env"
    return "layout" if callable(getattr(base, "plot_layout", None)) else None


def record_episode(env: Any, policy: Callable[[Any], Any], seed: int, path: Path) -> Path:
    """One greedy episode of ``policy`` from ``seed`` into ``path`` (a training run's videos)."""

    class Acting:
        act = staticmethod(policy)

    view = in_process_view(env)
    if view == "env":
        render = env.unwrapped.render_rgb
        tracks = greedy_episodes(Acting(), env, 1, seed, lambda e: render(480, 480))
        frames = tracks[0]["frames"]
        return write_video(path, [frames[i] for i in subsample(len(frames))])
    tracks = greedy_episodes(Acting(), env, 1, seed)
    return write_video(path, layout_frames(env, tracks))


# --------------------------------------------------------------------------- episodes


def greedy_episodes(
    agent: Any,
    env: Any,
    episodes: int,
    seed: int | None,
    frame: Callable[[Any], Any] | None = None,
) -> list[dict[str, Any]]:
    """``episodes`` greedy episodes from ``seed`` (the env reset with it first, then unseeded):
    each one's positions, goal, final achieved goal, return, length and success, and with
    ``frame`` the frame ``frame(env)`` gives after the reset and after every step."""
    return [_track(agent, env, seed if i == 0 else None, frame) for i in range(episodes)]


def _track(
    agent: Any, env: Any, seed: int | None, frame: Callable[[Any], Any] | None
) -> dict[str, Any]:
    import numpy as np

    from etgl_cli.episodes import greedy_episode

    positions: list[Any] = []
    frames: list[Any] = []

    def watch(obs: Any) -> None:
        positions.append(np.asarray(obs["achieved_goal"], dtype=float)[:2])
        if frame:
            frames.append(frame(env))

    episode = greedy_episode(env, agent.act, seed, watch)
    assert episode is not None  # nothing stops it
    last = episode.last_obs
    return {
        "positions": positions,
        "goal": np.asarray(last["desired_goal"], dtype=float)[:2],
        "final": np.asarray(last["achieved_goal"], dtype=float),
        "return": episode.add_return(),
        "length": episode.length,
        "success": episode.success,
        "frames": frames,
    }


def subsample(count: int) -> list[int]:
    """At most ``MAX_VIDEO_FRAMES`` indices out of ``count``, evenly, the last one kept."""
    stride = max(1, math.ceil(count / MAX_VIDEO_FRAMES))
    picked = list(range(0, count, stride))
    return picked if picked[-1] == count - 1 else [*picked, count - 1]


def layout_frames(env: Any, tracks: list[dict[str, Any]]) -> list[Any]:
    """Each step over the env's layout: the path so far, the agent, the goal, a caption."""
    import numpy as np

    from etgl_cli.plots import agg_figure

    draw = env.unwrapped.plot_layout
    steps = [(k, t) for k, track in enumerate(tracks) for t in range(len(track["positions"]))]
    fig = agg_figure(4.0, 4.3, dpi=72)
    frames = []
    for i in subsample(len(steps)):
        k, t = steps[i]
        positions, goal = tracks[k]["positions"], tracks[k]["goal"]
        fig.clear()
        ax = fig.add_axes((0.02, 0.02, 0.96, 0.88))
        draw(ax)
        path_so_far = np.array(positions[: t + 1])
        ax.plot(path_so_far[:, 0], path_so_far[:, 1], "-", color="tab:blue", linewidth=1.2)
        ax.plot(*positions[t], "o", color="tab:blue", markersize=6)
        ax.plot(*goal, "*", color="tab:orange", markersize=12)
        fig.suptitle(_caption(k, t, tracks), fontsize=9)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return frames


def _caption(k: int, t: int, tracks: list[dict[str, Any]]) -> str:
    last = t == len(tracks[k]["positions"]) - 1
    reached = tracks[k]["success"]
    ending = ("reached the goal" if reached else "did not reach the goal") if last else ""
    return f"episode {k + 1}, step {t} {ending}".strip()


def write_video(path: Path, frames: list[Any]) -> Path:
    """GIF through Pillow, MP4 (H.264) through imageio-ffmpeg."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        import imageio.v2 as imageio

        # yuv420p needs even sides; macro_block_size=1 keeps the frame as drawn.
        even = [f[: f.shape[0] // 2 * 2, : f.shape[1] // 2 * 2] for f in frames]
        with imageio.get_writer(path, fps=FPS, codec="libx264", macro_block_size=1) as writer:
            for frame in even:
                writer.append_data(frame)
        return path
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // FPS, loop=0)
    return path


# --------------------------------------------------------------------------- the two views


def record_video(
    agent: Any, path: Path, episodes: int, seed: int, view: str = "auto", source: Any = None
) -> Path:
    """The agent's first ``episodes`` greedy episodes from ``seed`` into ``path``.
    ``source``: (run folder, checkpoint, actor) the env view's child process restores."""
    check_video_path(path)
    if view not in VIEWS:
        raise UserError(f"--video-view '{view}' is not a view; use env, layout or auto.")
    env = agent.make_env()
    renders = callable(getattr(env.unwrapped, "render_rgb", None))
    draws = callable(getattr(env.unwrapped, "plot_layout", None))
    name = agent.config.env["name"]
    auto = view == "auto"
    if auto:
        view = "env" if renders and gl_backend() else "layout" if draws else "env"
    if view == "env" and not renders:
        env.close()
        hint = " (--video-view layout draws its layout)" if draws else ""
        raise UserError(f"The env '{name}' has no renderer of its own (render_rgb){hint}.")
    if view == "layout" and not draws:
        env.close()
        raise UserError(
            f"The env '{name}' draws no layout (it has no plot_layout); "
            + ("use --video-view env." if renders else "videos are for envs that draw.")
        )
    if view == "env":
        try:
            env.close()
            return _render_in_child(path, episodes, seed, source)
        except NoOffscreenGL as err:
            if not (auto and draws):
                raise
            import sys

            print(f"note: {err} Drawing its layout instead.", file=sys.stderr)
            env = agent.make_env()
    tracks = greedy_episodes(agent, env, episodes, seed)
    env.close()
    return write_video(path, layout_frames(env, tracks))


def _render_in_child(path: Path, episodes: int, seed: int, source: Any) -> Path:
    if source is None:
        raise UserError("--video-view env renders from a run folder; give the run.")
    backend = gl_backend()
    if backend is None:
        raise no_gl_error("no EGL or OSMesa library found, and MUJOCO_GL is not set")
    run_dir, checkpoint, actor = source
    job = {
        "run": str(run_dir),
        "checkpoint": checkpoint,
        "actor": actor,
        "path": str(path),
        "episodes": episodes,
        "seed": seed,
    }
    env = {**os.environ, "MUJOCO_GL": backend}
    if backend in ("egl", "osmesa"):
        env.setdefault("PYOPENGL_PLATFORM", backend)
    done = subprocess.run(
        [sys.executable, "-m", "etgl_cli.experiments.render_video", json.dumps(job)],
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        said = (done.stdout + done.stderr).strip()
        if said.startswith(NO_GL):
            raise no_gl_error(f"MUJOCO_GL={backend}: {said[len(NO_GL) :].strip(': ')}")
        last = said.splitlines()[-1] if said else f"exit {done.returncode}"
        raise UserError(f"Rendering the video failed: {last}")
    return path
