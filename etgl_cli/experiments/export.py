"""``etgl export RUN``: a run's greedy actor alone, as a file any PyTorch program loads.

The exported module maps (observation [B, o], desired goal [B, g]) to the greedy action
[B, a], with the action box's scaling inside (DDPG and TD3: tanh(MLP) scaled; SAC: its mean
action), for any batch size B. Formats: ``torch-export`` (``torch.export`` saved with
``torch.export.save``; load it with ``torch.export.load(path).module()``) and ``onnx`` (the
same program through torch's ONNX exporter, inputs ``observation`` and ``desired_goal``,
output ``action``; run it with onnxruntime, no torch needed). TorchScript is deprecated in
this torch, so it is not offered.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from etgl_cli.errors import UserError

FORMATS = {"torch-export": ".pt2", "onnx": ".onnx"}  # format: default suffix


def greedy_module(agent: Any) -> Any:
    """The agent's actor as ``(observation, desired_goal) -> action``."""
    import torch
    from torch import nn

    actor = agent.actor_module

    class GreedyActor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor = actor

        def forward(self, observation: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
            x = torch.cat([observation, desired_goal], dim=-1)
            if hasattr(self.actor, "mean_action"):  # SAC: the mean of its Gaussian
                return self.actor.mean_action(x)
            return self.actor(x)

    return GreedyActor().eval()


def _check_onnx() -> None:
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError:
        raise UserError(
            "--format onnx needs the onnx and onnxscript packages (torch's ONNX exporter), "
            "which are not installed: pip install -e '.[export]' (onnx, onnxscript and "
            "onnxruntime to run the file), or use --format torch-export."
        ) from None


def export_agent(agent: Any, path: Path, fmt: str = "torch-export") -> Path:
    import torch

    module = greedy_module(agent)
    env = agent.make_env()
    obs, _ = env.reset(seed=0)
    env.close()
    example = (
        torch.as_tensor(obs["observation"], dtype=torch.float32).repeat(2, 1),
        torch.as_tensor(obs["desired_goal"], dtype=torch.float32).repeat(2, 1),
    )
    batch = torch.export.Dim("batch")
    shapes = ({0: batch}, {0: batch})
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "onnx":
        _onnx_program(module, example, shapes).save(str(path))
        return path
    with torch.no_grad():
        program = torch.export.export(module, example, dynamic_shapes=shapes)
    torch.export.save(program, str(path))
    return path


def _onnx_program(module: Any, example: tuple[Any, ...], shapes: Any) -> Any:
    """torch's ONNX export of ``module``, its notes kept off the terminal: progress lines on
    stdout, warnings about the batch axis and torch internals, and log lines about optional
    packages (torchvision's operators when torchvision is not installed)."""
    import contextlib
    import io
    import logging
    import warnings

    import torch

    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)
    try:
        with (
            torch.no_grad(),
            contextlib.redirect_stdout(io.StringIO()),
            warnings.catch_warnings(),
        ):
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", FutureWarning)
            return torch.onnx.export(
                module,
                example,
                dynamo=True,
                dynamic_shapes=shapes,
                input_names=["observation", "desired_goal"],
                output_names=["action"],
            )
    finally:
        exporter_log.setLevel(level)


def export_format(fmt: str | None, out: Path | None) -> str:
    """The format asked for; without ``--format``, the one ``--out``'s suffix names (else
    torch-export). A suffix of the other format is refused: a file is never misnamed."""
    by_suffix = {suffix: name for name, suffix in FORMATS.items()}
    named = by_suffix.get(out.suffix.lower()) if out is not None else None
    if fmt is None:
        return named or "torch-export"
    fmt = fmt.lower()
    if fmt not in FORMATS:
        raise UserError(f"--format '{fmt}' is not an export format; use {' or '.join(FORMATS)}.")
    if out is not None and named is not None and named != fmt:
        raise UserError(
            f"--out '{out}' ends in {out.suffix}, the suffix of --format {named}, but --format "
            f"{fmt} writes a {FORMATS[fmt]} file: give --out "
            f"'{out.with_suffix(FORMATS[fmt])}', or --format {named}."
        )
    return fmt


def export_command(
    run: Annotated[Path, typer.Argument(help="A run folder.", show_default=False)],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="The file (default RUN/actor.pt2, or RUN/actor.onnx)."),
    ] = None,
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="torch-export or onnx (onnxruntime runs it); default: the one --out's suffix "
            "names (.pt2, .onnx), else torch-export.",
            show_default=False,
        ),
    ] = None,
    checkpoint: Annotated[
        str, typer.Option("--checkpoint", help="last or best (best.pt).")
    ] = "last",
    actor: Annotated[
        str | None,
        typer.Option("--actor", help="online or target; default: the run's eval_actor."),
    ] = None,
) -> None:
    """Export a run's greedy actor (observation + goal -> action) for use outside etgl."""
    from etgl_cli.api import load_agent, run_folder_config
    from etgl_cli.output_paths import check_output_file

    fmt = export_format(fmt, out)
    if fmt == "onnx":
        _check_onnx()
    run_folder_config(run, "export")  # a path that is no run is said before --out's problems
    name = f"actor{FORMATS[fmt]}"
    path = out if out is not None else run / name
    check_output_file(path, "--out", f"give a file name, such as '{path / name}'")
    agent = load_agent(run, actor, checkpoint, "export")
    path = export_agent(agent, path, fmt)
    how = (
        "onnxruntime.InferenceSession(path).run(None, {'observation': ..., 'desired_goal': ...})"
        if fmt == "onnx"
        else "torch.export.load(path).module()(observation, desired_goal)"
    )
    typer.echo(
        f"{path}: the {agent.actor} actor of {agent.checkpoint} ({agent.checkpoint_frames:,} "
        f"frames); {how} -> action"
    )
