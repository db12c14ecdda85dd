"""The Gymnasium adapter's settings (the id comes from the name: ``gym:ID``)."""

from __future__ import annotations

from typing import Any

from pydantic import Field, model_serializer

from etgl_cli.config import ConfigModel


class GymGoalEnvConfig(ConfigModel):
    """Settings of the Gymnasium adapter (the id comes from the name: ``gym:ID``)."""

    kwargs: dict[str, Any] = Field(
        default_factory=dict,
        description="Keyword arguments for gymnasium.make (e.g. continuing_task = false).",
    )
    max_episode_steps: int | None = Field(
        None, ge=1, description="Time limit override; default: the id's registered limit."
    )
    success_key: str = Field(
        "is_success",
        description="info key that marks success (falls back to 'success' when absent).",
    )
    end_at_success: bool = Field(
        False,
        description="End an episode at its first success, as the thesis's loop does (Algorithm "
        "2) and etgl's own envs: step() terminates when success is set, and compute_terminated "
        "is the env's own success test on goals (_is_success, which Gymnasium-Robotics' robot "
        "envs such as Fetch have; they never terminate otherwise). The Fetch presets set it.",
    )
    goal_from_qpos: list[int] | None = Field(
        None,
        description="qpos indices of the achieved goal for model access; default: "
        "0..goal_dim-1 when the achieved goal equals them after a reset.",
    )

    @model_serializer(mode="wrap")
    def _drop_unset(self, handler: Any) -> dict[str, Any]:
        """Leave None ("use the default behaviour") out: TOML has no null, and the run config
        stores sections as plain dicts, where ``exclude_none`` does not reach."""
        return {k: v for k, v in handler(self).items() if v is not None}
