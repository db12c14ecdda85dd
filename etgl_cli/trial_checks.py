"""Everything a new trial checks about its config before it writes a folder (``etgl train
--print-config`` runs the same checks): numerics, a schedule that fits its frames, the
components, the optional sinks' packages, the trackers and the video settings."""

from __future__ import annotations

from etgl_cli import numerics, tracking
from etgl_cli.build import Components, build_components
from etgl_cli.config import RunConfig, refuse_misfit_schedule, schedule_misfits
from etgl_cli.errors import UserError
from etgl_cli.records import TensorBoardSink


def check_video_settings(config: RunConfig, comps: Components) -> None:
    """``schedule.video_every`` refused where no video can be made, before a frame runs."""
    from etgl_cli.video import in_process_view, mp4_writer_missing

    if in_process_view(comps.eval_env) is None:
        raise UserError(
            f"schedule.video_every: the env '{comps.ctx.env_name}' neither draws a layout nor "
            "renders itself in this process (MuJoCo envs do where MUJOCO_GL=egl or osmesa is "
            "set before etgl starts, as `etgl train --video-every` does), so no video can be "
            "recorded; leave schedule.video_every unset."
        )
    if config.schedule.video_format == "mp4" and mp4_writer_missing():
        raise UserError(
            'schedule.video_format = "mp4" needs imageio and imageio-ffmpeg: pip install '
            "-e '.[video]', or use \"gif\"."
        )


def check_config(config: RunConfig, *, new_run: bool = True) -> Components:
    """Everything a new trial checks about its config before it writes a folder: numerics,
    a schedule that fits its frames (not for a restart, which goes on as it was made), the
    components (env, strategies, capabilities), the optional sinks' packages, the trackers
    and their servers, the video settings. ``--print-config`` runs the same checks."""
    numerics.require(config.numerics)
    comps = build_components(config)  # first: a bad env or strategy is the likelier mistake
    if new_run and schedule_misfits(config.schedule):
        comps.env.close()
        comps.eval_env.close()
        refuse_misfit_schedule(config.schedule)
    if config.tensorboard:
        TensorBoardSink.check_available()
    tracking.check_trackers(config.track)
    if config.schedule.video_every:
        check_video_settings(config, comps)
    return comps
