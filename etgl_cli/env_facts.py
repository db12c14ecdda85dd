"""What ``etgl envs`` and ``etgl envs show`` show: every registered environment in a line
(shapes, horizon, capabilities, source), one environment's facts in full, and its layout drawn
with the free coverage cells tinted (``--png``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from etgl_cli import registry
from etgl_cli.errors import UserError


def envs_table() -> Table:
    """Every registered environment: name, observation/goal/action shapes, horizon, source."""
    from etgl_cli.build import env_horizon
    from etgl_cli.protocols import env_capabilities

    table = Table(title="environments")
    table.add_column("name", style="bold", no_wrap=True)
    for column in ("obs", "goal", "action", "horizon", "capabilities", "source"):
        table.add_column(column)
    for name in registry.names("envs"):
        entry = registry.get("envs", name)
        if registry.is_family(entry.obj):
            table.add_row(f"{name}:ID", "-", "-", "-", "-", "-", entry.obj.family)
            continue
        env = entry.obj(entry.config_model())
        space = env.observation_space
        table.add_row(
            name,
            str(space["observation"].shape[0]),
            str(space["desired_goal"].shape[0]),
            box_text(env.action_space.low, env.action_space.high),
            str(env_horizon(env)),
            " ".join(sorted(env_capabilities(env))),
            getattr(entry.obj, "source", ""),
        )
        env.close()
    return table


def box_text(low: Any, high: Any) -> str:
    """A box's bounds in a few characters: ``2 in [-1, 1]`` when every dimension shares them,
    else each run of equal ones (``[-1, 1] x [-0.25, 0.25]``, ``[-1, 1]^3 x [0, 1]``)."""
    pairs = [
        (float(lo), float(hi)) for lo, hi in zip(low.reshape(-1), high.reshape(-1), strict=True)
    ]
    if len(set(pairs)) == 1:
        return f"{len(pairs)} in [{pairs[0][0]:g}, {pairs[0][1]:g}]"
    runs: list[list[Any]] = []
    for pair in pairs:
        if runs and runs[-1][0] == pair:
            runs[-1][1] += 1
        else:
            runs.append([pair, 1])
    return " x ".join(
        f"[{lo:g}, {hi:g}]" + (f"^{count}" if count > 1 else "") for (lo, hi), count in runs
    )


def show_env(name: str, png: Path | None, console: Console) -> None:
    """One environment's facts; with ``png``, its layout drawn to that file."""
    entry = registry.get("envs", name)
    if png is not None:
        _check_png_path(png)
        if not callable(getattr(entry.obj, "plot_layout", None)):
            drawable = ", ".join(registry.envs_offering("plot_layout")) or "none"
            raise UserError(
                f"Environment '{name}' has no layout drawing (plot_layout), so --png cannot "
                f"draw it; drop --png to see its facts. Environments with one: {drawable}."
            )
    member = registry.env_family(name)
    if member is not None:
        env = entry.obj(entry.config_model(), env_id=member[1])
    else:
        env = entry.obj(entry.config_model())
    try:
        console.print(env_facts(name, entry, env))
        if png is not None:
            _draw_layout(name, env, png)
            console.print(f"layout written to {png}")
    finally:
        env.close()


def _check_png_path(png: Path) -> None:
    if png.is_dir():
        raise UserError(f"--png {png} is a directory; give a file name, e.g. {png / 'maze.png'}.")
    if not png.parent.is_dir():
        problem = "is not a folder" if png.parent.exists() else "does not exist"
        raise UserError(
            f"--png {png}: the folder {png.parent} {problem}; create it or pick another path."
        )


def env_facts(name: str, entry: Any, env: Any) -> Table:
    """The facts of one built environment as a two-column table."""
    import gymnasium

    from etgl_cli.build import env_horizon
    from etgl_cli.protocols import HasCoverage, env_capabilities

    base = env.unwrapped
    rows: list[tuple[str, str]] = [
        ("name", name),
        ("description", entry.description),
        ("class", f"{entry.obj.__module__}:{entry.obj.__qualname__}"),
        ("source", str(getattr(base, "source", getattr(entry.obj, "source", "")) or "-")),
    ]
    space = env.observation_space
    if isinstance(space, gymnasium.spaces.Dict):
        first = ("observation", "achieved_goal", "desired_goal")
        keys = [k for k in first if k in space.spaces] + [k for k in space.spaces if k not in first]
        layout = "\n".join(f"{key}: {tuple(space[key].shape)} {space[key].dtype}" for key in keys)
        goal = space.spaces.get("desired_goal")
        goal_text = f"{goal.shape[0]} numbers (achieved_goal vs desired_goal)" if goal else "-"
    else:
        layout, goal_text = str(space), "-"
    rows += [("observation", layout), ("goal", goal_text)]
    act = env.action_space
    if isinstance(act, gymnasium.spaces.Box):
        low, high = act.low.reshape(-1), act.high.reshape(-1)
        action_text = f"Box {tuple(act.shape)} {act.dtype}\n" + "\n".join(
            f"a[{i}] in [{lo:g}, {hi:g}]" for i, (lo, hi) in enumerate(zip(low, high, strict=True))
        )
    else:
        action_text = str(act)
    rows += [
        ("action", action_text),
        ("horizon", str(env_horizon(env))),
        ("capabilities", " ".join(sorted(env_capabilities(env))) or "-"),
    ]
    note = getattr(base, "model_access_note", None)
    if note:
        rows.append(("model access", str(note)))
    rows.append(("config (defaults)", _config_text(entry)))
    if isinstance(base, HasCoverage):
        rows.append(("coverage grid", _coverage_grid_text(base.coverage_spec())))
    table = Table(title=f"environment {name}", show_header=False, show_lines=True)
    table.add_column("fact", style="bold", no_wrap=True)
    table.add_column("value")
    for key, value in rows:
        table.add_row(key, value)
    return table


def _coverage_grid_text(spec: Any) -> str:
    """A coverage spec in a line: its cells, box, what places a step, and how many are free."""
    sizes = " x ".join(str(n) for n in spec.free.shape)
    ranges = ", ".join(
        f"{axis} [{low:g}, {high:g}]"
        for axis, low, high in zip("xyz", spec.bounds[0::2], spec.bounds[1::2], strict=False)
    )
    where = (
        f"the observation's first {spec.dims} numbers"
        if spec.point == "observation"
        else "the achieved goal"
    )
    return (
        f"{sizes} cells of {spec.cell:g} over {ranges}, a step counted at {where}; "
        f"{int(spec.free.sum())} of {spec.free.size} free"
    )


def _config_text(entry: Any) -> str:
    model = getattr(entry.obj, "Config", None)
    if model is None or not model.model_fields:
        return "-"
    lines = []
    for field_name, info in model.model_fields.items():
        default = info.get_default(call_default_factory=True)
        text = f"{field_name} = {default!r}"
        lines.append(f"{text}: {info.description}" if info.description else text)
    return "\n".join(lines)


def _draw_layout(name: str, env: Any, png: Path) -> None:
    """``layout_figure``, saved."""
    fig = layout_figure(name, env)
    try:
        fig.savefig(png, format="png")
    except OSError as err:
        raise UserError(f"--png {png} could not be written ({err}).") from None


def layout_figure(name: str, env: Any) -> Any:
    """``plot_layout`` on an Agg canvas, free coverage cells tinted underneath, with its
    coordinates and a legend (start, goal, the free cells)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    from etgl_cli.plots import agg_figure, frame_layout
    from etgl_cli.protocols import HasCoverage

    base = env.unwrapped
    fig = agg_figure(6, 6, dpi=100)
    ax = fig.add_subplot()
    base.plot_layout(ax)
    spec = base.coverage_spec() if isinstance(base, HasCoverage) else None
    if spec is not None and spec.dims == 2:  # a 3-D grid has no flat tint to draw
        x0, _, y0, _ = spec.bounds
        cells = [
            Rectangle((x0 + i * spec.cell, y0 + j * spec.cell), spec.cell, spec.cell)
            for i, j in zip(*spec.free.nonzero(), strict=True)
        ]
        ax.add_collection(
            PatchCollection(
                cells,
                facecolor="tab:blue",
                edgecolor="tab:blue",
                alpha=0.12,
                linewidth=0.4,
                zorder=0,
                label="free coverage cells",
            ),
            autolim=False,
        )
    frame_layout(ax)
    ax.set_title(name)
    return fig
