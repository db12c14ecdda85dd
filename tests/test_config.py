"""Config precedence (preset -> file -> --set -> flags) and every bad-input message."""

from __future__ import annotations

from typing import ClassVar

import pytest

from etgl_cli import config as cfg
from etgl_cli.errors import UserError

DDPG = {"preset": "ddpg"}


def test_default_preset_is_etgl_with_the_perfect_model():
    config = cfg.resolve()
    assert config.preset == "etgl-model" and config.env["name"] == "wallmaze"
    assert config.explorer["name"] == "et-greedy" and config.explorer["model"] == "env"
    assert config.explorer["budget"] == 20 and config.explorer["decay"] == 0.9999988
    assert config.buffer["name"] == "gdrb" and config.buffer["beta_capacity"] == 1_000_000
    assert config.buffer["beta_retention"] == "fifo" and config.schedule.warmup == 20_000
    assert config.preset_values == "fidelity"
    assert config.returns["name"] == "longest"
    assert config.schedule.updates_per_episode == 10  # Table 5.2, Wall-maze


@pytest.mark.parametrize(
    ("env", "capacity"), [("wallmaze", 500_000), ("umaze", 500_000), ("pointpush", 1_000_000)]
)
def test_thesis_text_values_are_one_set_away(env: str, capacity: int) -> None:
    """Table 5.2 as printed: a reservoir D_beta of 5e5 (1e6 on Point-push), warm-up 2e5."""
    text = cfg.resolve(set_data={"preset_values": "thesis-text"}, flag_data={"env": env})
    assert text.preset_values == "thesis-text"
    assert text.buffer["beta_capacity"] == capacity
    assert text.buffer["beta_retention"] == "reservoir" and text.schedule.warmup == 200_000
    fidelity = cfg.resolve(flag_data={"env": env})
    assert fidelity.buffer["beta_capacity"] == 1_000_000
    assert fidelity.buffer["beta_retention"] == "fifo" and fidelity.schedule.warmup == 20_000
    # Everything else is the same in both value sets.
    a, b = text.model_dump(), fidelity.model_dump()
    for data in (a, b):
        data.pop("preset_values")
        data["schedule"].pop("warmup")
        data["buffer"] = {k: v for k, v in data["buffer"].items() if not k.startswith("beta_")}
    assert a == b


def test_value_set_reaches_a_strategy_switched_by_flag_and_baselines_keep_their_warmup() -> None:
    switched = cfg.resolve(
        set_data={"preset_values": "thesis-text"},
        flag_data={**DDPG, "buffer": {"name": "gdrb"}},
    )
    assert switched.buffer["beta_capacity"] == 500_000
    assert switched.buffer["beta_retention"] == "reservoir"
    ddpg = cfg.resolve(flag_data={**DDPG, "buffer": {"name": "gdrb"}})
    assert ddpg.buffer["beta_retention"] == "fifo" and ddpg.schedule.warmup == 200_000


@pytest.mark.parametrize("value", ["paper", 3, ""])
def test_unknown_value_set_is_a_user_error_naming_the_sets(value: object) -> None:
    with pytest.raises(UserError, match=r"fidelity \(.*\), thesis-text \(Tables 5.1-5.3"):
        cfg.resolve(set_data={"preset_values": value})


def test_the_value_sets_offered_are_the_ones_the_preset_declares(monkeypatch) -> None:
    """The core names no value set: a preset's own (names, or names with what each holds)
    are what a wrong preset_values is offered, and a preset without any says so."""
    from etgl_cli import registry

    real = registry.get("presets", "ddpg").obj

    class Declared(real):
        value_sets: ClassVar[dict[str, str]] = {
            "quick": "short runs",
            "long": "the thesis's budget",
        }

        def defaults(self, env: str, value_set: str = "quick") -> dict:
            return super().defaults(env)

    class Plain(real):
        value_sets = ("a", "b")

    class NoSets(real):
        value_sets = ()

    made = {"declared": Declared, "plain": Plain, "none": NoSets}
    original = registry.get

    def get(kind: str, name: str) -> registry.Entry:
        if kind == "presets" and name in made:
            return registry.Entry(kind, name, made[name])
        return original(kind, name)

    monkeypatch.setattr(registry, "get", get)
    assert cfg.resolve(file_data={"preset": "declared"}).preset_values == "quick"
    for preset, said in (
        ("declared", "its value sets are quick (short runs), long (the thesis's budget)"),
        ("plain", "its value sets are a, b, the first the default (e.g. --set preset_values=b)"),
        ("none", "which has none; leave preset_values out"),
    ):
        with pytest.raises(UserError) as err:
            cfg.resolve(file_data={"preset": preset, "preset_values": "fidelity"})
        assert said in str(err.value) and "thesis-text" not in str(err.value), preset


def test_ddpg_preset_defaults_for_wallmaze_and_mujoco_noise():
    wall = cfg.resolve(flag_data=DDPG)
    assert wall.preset == "ddpg" and wall.env["name"] == "wallmaze"
    assert wall.explorer == {"name": "gaussian", "sigma": 0.2, "noise_probability": 1.0}
    assert wall.buffer["capacity"] == 1_000_000
    assert wall.schedule.updates_per_episode == 20 and wall.schedule.warmup == 200_000
    umaze = cfg.resolve(flag_data={**DDPG, "env": {"name": "umaze"}})
    assert umaze.explorer == {"name": "gaussian", "sigma": [0.3, 0.05], "noise_probability": 1.0}
    # the point robot's (move, turn) pair fits no other action: elsewhere one sigma for all
    fetch = cfg.resolve(flag_data={"preset": "ddpg-her", "env": {"name": "gym:FetchPush-v4"}})
    assert fetch.explorer["sigma"] == 0.2


def test_presets_carry_per_environment_values_into_switched_strategies():
    umaze = cfg.resolve(flag_data={"preset": "etgl-model", "env": {"name": "umaze"}})
    assert umaze.explorer["budget"] == 40 and umaze.explorer["delta"] == 0.2
    push = cfg.resolve(flag_data={"preset": "etgl-buffer", "env": {"name": "pointpush"}})
    assert push.explorer["decay"] == 0.9999992 and push.schedule.updates_per_episode == 20
    assert push.buffer["beta_capacity"] == 1_000_000
    # Switching the explorer of the DDPG preset by flag brings the U-maze budget along.
    switched = cfg.resolve(
        flag_data={**DDPG, "env": {"name": "umaze"}, "explorer": {"name": "et-greedy"}}
    )
    assert switched.explorer["budget"] == 40
    her = cfg.resolve(flag_data={"preset": "ddpg-her", "env": {"name": "wallmaze"}})
    assert her.relabel == {"name": "her", "strategy": "future", "k": 5}


def test_precedence_file_then_set_then_flags():
    file_data = {"seed": 1, "schedule": {"frames": 1000, "warmup": 10}, "explorer": {"sigma": 0.5}}
    set_data = cfg.parse_set(["schedule.frames=2000", "explorer.sigma=0.4"])
    flags = {"schedule": {"frames": 3000}, **DDPG}
    config = cfg.resolve(file_data=file_data, set_data=set_data, flag_data=flags)
    assert config.seed == 1  # file only
    assert config.schedule.warmup == 10  # file only
    assert config.explorer["sigma"] == 0.4  # --set beats file
    assert config.schedule.frames == 3000  # flag beats --set
    # A source that does not mention a key keeps the preset value.
    assert config.schedule.batch_size == 128


def test_set_values_parse_as_toml_literals():
    data = cfg.parse_set(["a.b=3", "a.c=0.5", "a.d=true", "a.e=[1, 2]", "a.f=word"])
    assert data == {"a": {"b": 3, "c": 0.5, "d": True, "e": [1, 2], "f": "word"}}


def test_resolved_config_round_trips_through_toml(tmp_path):
    config = cfg.resolve(set_data=cfg.parse_set(["seed=7", "schedule.frames=1234"]))
    assert config.preset == "etgl-model"  # nested strategy configs (density) round-trip too
    path = tmp_path / "config.toml"
    path.write_text(cfg.dump_for_file(config))
    again = cfg.resolve(file_data=cfg.load_config_file(path))
    assert again == config


def test_yaml_config_file(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("seed: 3\nschedule:\n  frames: 500\n")
    config = cfg.resolve(file_data=cfg.load_config_file(path))
    assert config.seed == 3 and config.schedule.frames == 500


@pytest.mark.parametrize(
    ("kwargs", "needles"),
    [
        ({"flag_data": {"env": {"name": "wallmase"}}}, ["wallmase", "Did you mean 'wallmaze'"]),
        ({"flag_data": {"explorer": {"name": "gausian"}}}, ["gausian", "gaussian"]),
        ({"flag_data": {"buffer": {"name": "fifoo"}}}, ["fifoo", "fifo"]),
        ({"flag_data": {"returns": {"name": "one_step"}}}, ["one_step", "one-step"]),
        ({"flag_data": {"preset": "dpg"}}, ["dpg", "ddpg"]),
        ({"set_data": {"explorer": {"sigmaa": 0.1}}}, ["explorer.sigmaa", "sigma"]),
        ({"set_data": {"schedul": {"frames": 1}}}, ["schedul", "schedule"]),
        ({"set_data": {"schedule": {"framez": 1}}}, ["schedule.framez", "frames"]),
        ({"set_data": {"gamma": 1.5}}, ["gamma", "1.5", "less than or equal to 1"]),
        ({"set_data": {"gamma": 0}}, ["gamma", "greater than 0"]),
        ({"flag_data": {"schedule": {"frames": -5}}}, ["schedule.frames", "-5"]),
        ({"set_data": {"schedule": {"batch_size": -1}}}, ["schedule.batch_size", "-1"]),
        ({"set_data": {"explorer": {"sigma": -0.1}}}, ["explorer.sigma", "sigma must be >= 0"]),
    ],
)
def test_bad_values_name_the_offender_and_the_choices(kwargs, needles):
    kwargs = {**kwargs, "flag_data": {**DDPG, **kwargs.get("flag_data", {})}}
    with pytest.raises(UserError) as err:
        cfg.resolve(**kwargs)
    message = str(err.value)
    for needle in needles:
        assert needle in message
    assert "\n" not in message.strip()


@pytest.mark.parametrize("item", ["noequals", "=3", "a..b=1", ".a=1"])
def test_malformed_set(item):
    with pytest.raises(UserError, match="malformed"):
        cfg.parse_set([item])


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        cfg.load_config_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = = 3\n")
    with pytest.raises(UserError, match="not valid TOML"):
        cfg.load_config_file(bad)
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("seed: [1, 2\n")
    with pytest.raises(UserError, match="not valid YAML"):
        cfg.load_config_file(bad_yaml)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(UserError, match="table of settings"):
        cfg.load_config_file(listy)


def test_set_options_apply_to_a_strategy_switched_by_flag():
    config = cfg.resolve(
        set_data=cfg.parse_set(["explorer.model=buffer", "explorer.budget=3"]),
        flag_data={**DDPG, "explorer": {"name": "et-greedy"}},
    )
    assert config.explorer["name"] == "et-greedy"
    assert config.explorer["model"] == "buffer" and config.explorer["budget"] == 3


def test_switching_a_strategy_drops_the_old_options():
    # The preset's explorer options (sigma) must not leak into a different explorer, and
    # the new one starts from the preset's values for it.
    data = cfg.merge({"explorer": {"name": "a", "sigma": 1}}, {"explorer": {"name": "b"}})
    assert data == {"explorer": {"name": "b"}}
    data = cfg.merge({"explorer": {"name": "a", "sigma": 1}}, {"explorer": {"sigma": 2}})
    assert data == {"explorer": {"name": "a", "sigma": 2}}


# ------------------------------------------------------------------ settings that do not apply


@pytest.mark.parametrize(
    ("sets", "needle"),
    [
        (["explorer.delta=0.3"], 'explorer.delta applies only when explorer.model is "buffer"'),
        (["explorer.max_groups=5"], "explorer.max_groups applies only when explorer.model"),
        (["explorer.model=buffer", "explorer.batch=levels"], "explorer.batch applies only when"),
        (["explorer.max_walk_steps=3"], "explorer.max_walk_steps applies only when"),
        (["preset=sac", "schedule.updates_per_episode=5"], "is unset (here it is 12)"),
        (["schedule.update_every=4", "schedule.update_scale=frames"], "schedule.update_scale"),
    ],
)
def test_a_setting_that_does_not_apply_is_refused(sets: list[str], needle: str) -> None:
    with pytest.raises(UserError, match="so it would do nothing") as err:
        cfg.resolve(set_data=cfg.parse_set(sets))
    assert needle in str(err.value)


def test_a_setting_that_applies_is_taken_and_the_presets_own_values_pass(tmp_path) -> None:
    buffer = cfg.resolve(set_data=cfg.parse_set(["explorer.model=buffer", "explorer.delta=0.3"]))
    assert buffer.explorer["delta"] == 0.3
    realtime = cfg.parse_set(["explorer.model=realtime", "explorer.max_walk_steps=3"])
    assert cfg.resolve(set_data=realtime).explorer["max_walk_steps"] == 3
    # The preset carries delta for every model: its own value changes nothing, so it passes,
    # and a run's saved config (every field written out) can be fed back whole.
    for preset in ("etgl-model", "sac"):
        saved = cfg.resolve(set_data=cfg.parse_set([f"preset={preset}"]))
        path = tmp_path / f"{preset}.toml"
        path.write_text(cfg.dump_for_file(saved))
        assert cfg.resolve(file_data=cfg.load_config_file(path)) == saved


@pytest.mark.parametrize(
    ("env", "preset"),
    [("metaworld:window-open-v3", "ddpg"), ("gym:FetchPush-v4", "ddpg-her")],
)
def test_epsilon_t_greedy_switched_in_counts_the_hand_as_the_etgl_presets_do(env, preset):
    """An ablation's "DDPG + epsilon_t-greedy" on Meta-World or Fetch counts what etgl-model
    counts there (the hand the model declares), not the object the achieved goal follows."""
    switched = cfg.resolve(
        flag_data={"preset": preset, "env": {"name": env}, "explorer": {"name": "et-greedy"}}
    )
    etgl = cfg.resolve(
        flag_data={
            "preset": "etgl-model" if preset == "ddpg" else "etgl-model-her",
            "env": {"name": env},
        }
    )
    for config in (switched, etgl):
        assert (config.explorer["model"], config.explorer["density_on"]) == ("env", "model")
        assert config.explorer["density"]["cell"] == 0.02
    umaze = cfg.resolve(
        flag_data={"preset": "ddpg", "env": {"name": "umaze"}, "explorer": {"name": "et-greedy"}}
    )
    assert umaze.explorer["density_on"] == "achieved_goal"


@pytest.mark.parametrize(
    ("env", "preset", "group_on"),
    [
        ("metaworld:button-press-topdown-v3", "etgl-buffer", "point"),
        ("gym:FetchPush-v4", "etgl-model-her", "point"),
        ("umaze", "etgl-buffer", "achieved_goal"),
    ],
)
def test_the_buffer_model_groups_on_the_hand_where_phi_counts_it(env, preset, group_on):
    """B_M on Meta-World and Fetch groups on (and phi counts) the hand, as the perfect model
    counts it there; elsewhere on the achieved goal, the agent's position (authors' code)."""
    config = cfg.resolve(
        flag_data={"preset": preset, "env": {"name": env}, "explorer": {"model": "buffer"}}
    )
    assert config.explorer["group_on"] == group_on


def test_meta_world_presets_take_the_authors_settings():
    """AlphaExploration's our_method (ETGL-DDPG) and PG-baselines (SB3 DDPG/TD3/SAC) values."""
    etgl = cfg.resolve(
        flag_data={"preset": "etgl-model", "env": {"name": "metaworld:button-press-v3"}}
    )
    # main.py's max_steps = 100 reaches only their Wall-maze: a Meta-World episode is 500 steps
    assert etgl.env["max_episode_steps"] == 500
    s = etgl.schedule
    assert (s.frames, s.warmup, s.batch_size, s.updates_per_episode) == (2_000_000, 500, 512, 250)
    assert s.warmup_acting == "actor"  # a0596f9's get_action: no tree during warm-up
    assert etgl.algo["update_order"] == "actor-first"  # agent.py's update
    assert etgl.buffer["e_share"] == "authors"  # a0596f9: int(progress * num_updates) from D_e
    assert (s.eval_every, s.eval_episodes) == (10_000, 10)
    assert (etgl.algo["actor_lr"], etgl.algo["critic_lr"], etgl.algo["tau"]) == (4e-4, 1e-3, 0.01)
    explorer = etgl.explorer
    assert (explorer["budget"], explorer["decay"], explorer["floor"]) == (60, 0.999998, 0.01)
    assert (explorer["stop"], explorer["least"]) == ("goal", "last")  # agent.py's RRT
    assert explorer["decay_on"] == "every-step"  # its get_action, on every call
    assert explorer["density"]["cell"] == 0.02
    assert explorer["density"]["origin"] == [-0.5, 0.0, -0.5]
    assert etgl.buffer["beta_capacity"] == 1_000_000
    for preset in ("ddpg", "td3", "sac"):
        base = cfg.resolve(flag_data={"preset": preset, "env": {"name": "metaworld:soccer-v3"}})
        assert base.env["max_episode_steps"] == 500  # Meta-World's own
        assert (base.schedule.update_every, base.schedule.warmup) == (2, 100)
        assert (base.algo["actor_lr"], base.algo["critic_lr"], base.algo["tau"]) == (
            3e-4,
            3e-4,
            0.005,
        )
        assert base.explorer == {**base.explorer, "name": "gaussian", "sigma": 0.15}
    switched = cfg.resolve(
        flag_data={
            "preset": "sac",
            "algo": {"name": "ddpg"},
            "env": {"name": "metaworld:soccer-v3"},
        }
    )  # --algo keeps the preset's Meta-World values
    assert (switched.algo["actor_lr"], switched.algo["tau"]) == (3e-4, 0.005)
    fifo = cfg.resolve(
        flag_data={
            "preset": "etgl-buffer",
            "algo": {"name": "td3"},
            "buffer": {"name": "fifo"},
            "env": {"name": "metaworld:soccer-v3"},
        }
    )  # the Meta-World values a switched strategy has a field for, and no others
    assert (fifo.algo["actor_lr"], fifo.algo["critic_lr"]) == (4e-4, 1e-3)
    assert "update_order" not in fifo.algo and "e_share" not in fifo.buffer
    assert fifo.explorer["model"] == "buffer" and fifo.explorer["stop"] == "goal"
    noisy = cfg.resolve(
        flag_data={
            "preset": "etgl-model",
            "explorer": {"name": "gaussian"},
            "env": {"name": "metaworld:soccer-v3"},
        }
    )
    assert "stop" not in noisy.explorer
    tree = cfg.resolve(
        flag_data={
            "preset": "ddpg",
            "explorer": {"name": "et-greedy"},
            "env": {"name": "metaworld:soccer-v3"},
        }
    )  # a baseline with the explorer switched in grows the same tree
    assert (tree.explorer["stop"], tree.explorer["least"], tree.explorer["budget"]) == (
        "goal",
        "last",
        60,
    )
    umaze = cfg.resolve(flag_data={"preset": "etgl-model", "env": {"name": "umaze"}})
    assert umaze.schedule.batch_size == 128 and umaze.explorer["budget"] == 40  # untouched
