"""A third-party explorer in a coverage study: what it declares (``etgl_cli.protocols``) is all
``etgl coverage`` and ``--quick`` need; the core writes none of its option names."""

from __future__ import annotations

import csv
import importlib.metadata
from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np
import pytest
import tomllib
from pydantic import Field
from typer.testing import CliRunner

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import ActionChoice, Obs, Policy, Transition
from etgl_cli.seeding import generator_state, set_generator_state


class StrideConfig(ConfigModel):
    """Settings of the held random action."""

    stride: int = Field(4, ge=1, description="N: steps each random action is held.")


class StrideExplorer:
    """A uniform random action held for ``stride`` steps (a plugin of the test's own)."""

    Config = StrideConfig
    progress_columns: ClassVar[dict[str, str]] = {"held": "held"}

    @classmethod
    def budget_settings(cls, budget: int) -> dict[str, Any]:
        return {"stride": budget}

    @classmethod
    def rescaled_settings(cls, options: dict[str, Any], shorter_by: float) -> dict[str, Any]:
        return {"stride": max(1, round(options["stride"] / shorter_by))}

    def __init__(self, config: StrideConfig, ctx: Any) -> None:
        self.stride = config.stride
        self.rng = ctx.rng("explorer")
        self.low = np.asarray(ctx.action_low, dtype=np.float32)
        self.high = np.asarray(ctx.action_high, dtype=np.float32)
        self.left = 0
        self.action = self.low.copy()

    def begin_episode(self, obs: Obs) -> None:
        self.left = 0

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        if self.left == 0:
            self.action = self.rng.uniform(self.low, self.high).astype(np.float32)
            self.left = self.stride
        self.left -= 1
        return ActionChoice(self.action.copy(), exploratory=True)

    def observe(self, transition: Transition, stored: bool) -> None:
        pass

    def stats(self) -> dict[str, float]:
        return {"held": float(self.left)}

    def state_dict(self) -> dict[str, Any]:
        return {"rng": generator_state(self.rng), "left": self.left, "action": self.action}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
        self.left, self.action = int(state["left"]), np.asarray(state["action"], np.float32)


@pytest.fixture
def stride_plugin(monkeypatch: pytest.MonkeyPatch) -> None:
    """``stride`` registered under etgl.explorers, and a catalogue (etgl.coverage) with its
    column over ddpg's agent and one whose explorer (Gaussian noise) declares no budget."""
    from etgl_cli import registry
    from etgl_cli.experiments import catalogue

    real_points = registry._entry_points

    def points(kind: str) -> dict[str, Any]:
        found = dict(real_points(kind))
        if kind == "explorers":
            found["stride"] = SimpleNamespace(name="stride", load=lambda: StrideExplorer)
        return found

    mine = catalogue.CoverageCatalogue(
        explorers=[
            catalogue.ExplorerChoice("stride", "ddpg", "stride", "held random actions"),
            catalogue.ExplorerChoice("noise", "ddpg", None, "ddpg's Gaussian noise"),
        ]
    )
    real_groups = importlib.metadata.entry_points
    fake = [*real_groups(group="etgl.coverage"), SimpleNamespace(name="zz", load=lambda: mine)]

    def groups(group: str, **kw: Any) -> Any:
        return fake if group == "etgl.coverage" else real_groups(group=group, **kw)

    monkeypatch.setattr(registry, "_entry_points", points)
    monkeypatch.setattr(importlib.metadata, "entry_points", groups)
    registry.get.cache_clear()
    catalogue.installed.cache_clear()
    yield
    registry.get.cache_clear()
    catalogue.installed.cache_clear()


def coverage(out: Path, *args: str) -> Any:
    from etgl_cli.cli import app

    base = ["coverage", "--env", "wallmaze", "--pure", "--frames", "600", "--n-seeds", "1"]
    return CliRunner().invoke(app, [*base, "--workers", "1", "--out", str(out), *args])


def test_a_third_party_explorer_enters_a_coverage_study(stride_plugin, tmp_path: Path) -> None:
    out = tmp_path / "cov"
    result = coverage(out, "--explorers", "stride", "--budget", "2,8", "--scale-threshold")
    assert result.exit_code == 0, result.output
    with open(out / "coverage.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["explorer"], r["budget"]) for r in rows] == [("stride", "2"), ("stride", "8")]
    for budget in (2, 8):  # N reached the explorer's own setting, and nothing else of it did
        trial = out / "trials" / f"stride_N{budget}_s0"
        config = tomllib.loads((trial / "config.toml").read_text())
        assert config["explorer"] == {"name": "stride", "stride": budget}
        assert config["schedule"]["updates_per_episode"] == 0  # --pure: no learning
        assert np.load(trial / "visits.npy").sum() >= 600
    assert "stride" in (out / "coverage.md").read_text()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--explorers", "stride", "--set", "explorer.stride=3"], "sets it itself from --budget"),
        (["--explorers", "noise"], "Explorer 'gaussian' declares no budget N"),
    ],
)
def test_what_the_explorer_declares_decides_what_coverage_refuses(
    stride_plugin, tmp_path: Path, args: list[str], words: str
) -> None:
    out = tmp_path / "cov"
    result = coverage(out, "--budget", "2", *args)
    assert result.exit_code == 2, result.output
    assert words in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not out.exists()


def test_quick_rescales_what_a_third_party_explorer_declares(stride_plugin) -> None:
    from etgl_cli import config as cfg
    from etgl_cli.experiments.quick import quick_settings

    config = cfg.resolve(
        flag_data={
            "preset": "ddpg",
            "env": "wallmaze",
            "explorer": {"name": "stride", "stride": 40},
        }
    )
    assert quick_settings(config, 300_000, set())["explorer"] == {"stride": 2}  # 40 / 20
    assert "explorer" not in quick_settings(config, 300_000, {"explorer.stride"})
