"""Coverage (thesis 5.3): the visit grid, the threshold, ``etgl coverage``'s parsing and report."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from etgl_cli import config as cfg
from etgl_cli.config import CoverageConfig
from etgl_cli.coverage import (
    VisitGrid,
    coverage_of,
    effective_threshold,
    env_threshold,
)
from etgl_cli.errors import UserError
from etgl_cli.experiments import coverage as exp
from etgl_cli.experiments import coverage_figures
from etgl_cli.experiments import coverage_report as cov_report
from etgl_cli.experiments import coverage_request as request_
from etgl_cli.experiments.catalogue import installed
from etgl_cli.protocols import CoverageSpec

# A 4 x 3 grid of 0.5 cells over x in [0, 2], y in [0, 1.5]; cell (3, 0) is not free.
FREE = np.ones((4, 3), dtype=bool)
FREE[3, 0] = False
SPEC = CoverageSpec(bounds=(0.0, 2.0, 0.0, 1.5), cell=0.5, free=FREE)


def counts_after(points: list[tuple[float, float]]) -> np.ndarray:
    grid = VisitGrid(SPEC)
    for p in points:
        grid.add(np.asarray(p, dtype=np.float32))
    return grid.counts


def only(i: int, j: int) -> np.ndarray:
    out = np.zeros((4, 3))
    out[i, j] = 1
    return out


# --------------------------------------------------------------------------- cell indexing


@pytest.mark.parametrize(
    ("point", "cell"),
    [
        ((0.0, 0.0), (0, 0)),  # the box's lower-left corner
        ((0.25, 0.25), (0, 0)),
        ((0.49, 0.99), (0, 1)),
        ((0.5, 0.0), (1, 0)),  # on the border x = 0.5: the right cell (its lower-left corner)
        ((0.5, 1.0), (1, 2)),  # on two borders at once: the upper-right cell
        ((1.99, 0.5), (3, 1)),
        ((2.0, 0.7), (3, 1)),  # on the box's right edge: the last column
        ((1.2, 1.5), (2, 2)),  # on the box's top edge: the last row
        ((2.0, 1.5), (3, 2)),  # the box's upper-right corner
    ],
)
def test_add_indexes_cells_by_their_lower_left_corner(point, cell) -> None:
    np.testing.assert_array_equal(counts_after([point]), only(*cell))


@pytest.mark.parametrize(
    "point", [(-0.01, 0.5), (2.01, 0.5), (1.0, -1e-6), (1.0, 1.6), (math.nan, 0.5)]
)
def test_points_outside_the_box_count_in_no_cell(point) -> None:
    grid = VisitGrid(SPEC)
    grid.add(np.asarray(point))
    assert grid.counts.sum() == 0
    assert grid.outside == 1


def test_each_cells_lower_left_corner_lands_in_that_cell_on_the_wallmaze_grid() -> None:
    from etgl_plugins.envs.wallmaze.env import WallMaze

    spec = WallMaze().coverage_spec()
    x0, _, y0, _ = spec.bounds
    nx, ny = spec.free.shape
    assert (nx, ny) == (20, 20)
    grid = VisitGrid(spec)
    # the corner of (i, j) and a point just inside its upper-right corner: 2 visits each
    for i in range(nx):
        for j in range(ny):
            grid.add(np.array([x0 + i * spec.cell, y0 + j * spec.cell]))
            grid.add(np.array([x0 + (i + 1) * spec.cell - 1e-9, y0 + (j + 1) * spec.cell - 1e-9]))
    np.testing.assert_array_equal(grid.counts, np.full((nx, ny), 2.0))
    # Wall-maze's cell centres (integers) are the corners of the 0.5 cells (1 + 2k, 1 + 2k)
    one = VisitGrid(spec)
    one.add(np.array([0.0, 0.0], np.float32))
    one.add(np.array([9.0, 3.0], np.float32))
    assert one.counts[1, 1] == 1 and one.counts[19, 7] == 1 and one.counts.sum() == 2


def test_add_batch_counts_as_many_adds() -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.2, 2.2, size=(500, 2))
    points[:5] = [[0.5, 1.0], [2.0, 1.5], [0.0, 0.0], [np.nan, 1.0], [2.0, 0.0]]
    one_by_one = VisitGrid(SPEC)
    for p in points:
        one_by_one.add(p)
    batched = VisitGrid(SPEC)
    batched.add_batch(points[:123])
    batched.add_batch(points[123:])
    np.testing.assert_array_equal(batched.counts, one_by_one.counts)
    assert batched.outside == one_by_one.outside > 0
    assert batched.total + batched.outside == 500
    assert batched.counts.dtype == np.float64


# A 3-D grid of 0.25 cubes over x [0, 1], y [0, 0.5], z [-0.5, 0]: 4 x 2 x 2 cells, counting
# the observation's first three numbers (a hand's position).
SPEC_3D = CoverageSpec(
    bounds=(0.0, 1.0, 0.0, 0.5, -0.5, 0.0),
    cell=0.25,
    free=np.ones((4, 2, 2), dtype=bool),
    point="observation",
)


@pytest.mark.parametrize(
    ("point", "cell"),
    [
        ((0.0, 0.0, -0.5), (0, 0, 0)),  # the box's lowest corner
        ((0.3, 0.1, -0.3), (1, 0, 0)),
        ((0.5, 0.25, -0.25), (2, 1, 1)),  # on three borders: the upper cell of each
        ((1.0, 0.5, 0.0), (3, 1, 1)),  # the box's highest corner: the last cells
        ((0.99, 0.01, -0.26, 7.0), (3, 0, 0)),  # numbers past the third are not read
    ],
)
def test_a_3d_grid_indexes_cubes_by_their_lowest_corner(point, cell) -> None:
    grid = VisitGrid(SPEC_3D)
    grid.add(np.asarray(point))
    expected = np.zeros((4, 2, 2))
    expected[cell] = 1
    np.testing.assert_array_equal(grid.counts, expected)
    assert grid.outside == 0


def test_a_3d_grid_counts_batches_as_single_points_and_keeps_its_state() -> None:
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.6, 1.1, size=(400, 5))  # many outside on some axis
    points[:3] = [[0.5, 0.25, -0.25, 0, 0], [1.0, 0.5, 0.0, 0, 0], [0.2, np.nan, -0.1, 0, 0]]
    one_by_one = VisitGrid(SPEC_3D)
    for p in points:
        one_by_one.add(p)
    batched = VisitGrid(SPEC_3D)
    batched.add_batch(points[:150])
    batched.add_batch(points[150:])
    np.testing.assert_array_equal(batched.counts, one_by_one.counts)
    assert batched.outside == one_by_one.outside > 0
    assert batched.total + batched.outside == 400
    inside = np.all((points[:, :3] >= [0, 0, -0.5]) & (points[:, :3] <= [1, 0.5, 0]), axis=1)
    assert batched.total == int(inside.sum())
    restored = VisitGrid(SPEC_3D)
    restored.load_state_dict(batched.state_dict())
    np.testing.assert_array_equal(restored.counts, batched.counts)
    # 3 of the 16 cubes reach 5 visits: coverage 3/16 at K = 5, by hand
    five = VisitGrid(SPEC_3D)
    for cell in ((0, 0, 0), (3, 1, 1), (2, 0, 1)):
        for _ in range(5):
            five.add(np.array([0.1 + 0.25 * cell[0], 0.1 + 0.25 * cell[1], -0.4 + 0.25 * cell[2]]))
    five.add(np.array([0.6, 0.3, -0.1]))
    assert five.coverage(5) == 3 / 16


def test_a_spec_counting_the_observation_is_fed_the_observations() -> None:
    from types import SimpleNamespace

    from etgl_cli.coverage import points_of

    episode = SimpleNamespace(next_obs=np.ones((3, 6)), next_achieved=np.zeros((3, 2)))
    assert points_of(SPEC_3D, episode) is episode.next_obs
    assert points_of(SPEC, episode) is episode.next_achieved


@pytest.mark.parametrize(
    ("bounds", "free", "point", "message"),
    [
        ((0, 1, 0, 1, 0), np.ones((2, 2), bool), "achieved_goal", "2 or 3"),
        ((0, 1, 0, 1, 0, 1), np.ones((2, 2), bool), "achieved_goal", "3-D free array"),
        ((0, 1, 0, 1), np.ones((2, 2, 2), bool), "achieved_goal", "2-D free array"),
        ((0, 1, 0, 1), np.ones((2, 2), bool), "hand", "achieved_goal or observation"),
    ],
)
def test_a_malformed_coverage_spec_is_refused(bounds, free, point, message) -> None:
    with pytest.raises(ValueError, match=message):
        CoverageSpec(bounds=bounds, cell=0.5, free=free, point=point)


# --------------------------------------------------------------------------- coverage value


def test_coverage_of_a_hand_made_grid() -> None:
    grid = VisitGrid(SPEC)
    # visits per cell, by hand: (0,0) x3, (0,1) x2, (1,2) x5, (3,0) x9 (not free), (2,1) x3
    for cell, times in {(0, 0): 3, (0, 1): 2, (1, 2): 5, (3, 0): 9, (2, 1): 3}.items():
        for _ in range(times):
            grid.add(np.array([cell[0] * 0.5 + 0.1, cell[1] * 0.5 + 0.1]))
    # 11 free cells; at K = 3: (0,0), (1,2), (2,1) -> 3/11; the non-free (3,0) never counts
    assert grid.coverage(3) == pytest.approx(3 / 11)
    assert grid.coverage(2) == pytest.approx(4 / 11)
    assert grid.coverage(5) == pytest.approx(1 / 11)
    assert grid.coverage(6) == 0.0
    assert grid.coverage(0.5) == pytest.approx(4 / 11)  # a scaled K below 1: any visit
    assert coverage_of(grid.counts, FREE, 3) == grid.coverage(3)


def test_coverage_of_refuses_a_grid_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match="do not match"):
        coverage_of(np.zeros((3, 4)), FREE, 1)


# --------------------------------------------------------------------------- state


def test_state_round_trip_continues_identically(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    first, second = rng.uniform(-0.1, 2.1, (200, 2)), rng.uniform(-0.1, 2.1, (200, 2))
    straight = VisitGrid(SPEC)
    for p in [*first, *second]:
        straight.add(p)
    before = VisitGrid(SPEC)
    for p in first:
        before.add(p)
    state = before.state_dict()
    resumed = VisitGrid(SPEC)
    resumed.load_state_dict(state)
    for p in second:
        resumed.add(p)
    np.testing.assert_array_equal(resumed.counts, straight.counts)
    assert resumed.outside == straight.outside
    resumed.save(tmp_path / "visits.npy")
    saved = np.load(tmp_path / "visits.npy")
    assert saved.dtype == np.float64 and saved.shape == (4, 3)
    np.testing.assert_array_equal(saved, straight.counts)
    other = VisitGrid(CoverageSpec(bounds=(0, 1, 0, 1), cell=0.5, free=np.ones((2, 2), bool)))
    with pytest.raises(ValueError, match="shape"):
        other.load_state_dict(state)


# --------------------------------------------------------------------------- threshold


def test_env_thresholds_follow_table_5_5() -> None:
    assert [env_threshold(e) for e in ("wallmaze", "wallmaze-s1", "umaze", "pointpush")] == [
        1000,
        1000,
        250,
        200,
    ]


@pytest.mark.parametrize(
    ("env", "sets", "frames", "expected"),
    [
        ("wallmaze", {}, 300_000, 1000.0),  # unscaled: K whatever the frames
        ("wallmaze", {"scale_threshold": True}, 300_000, 300.0),  # 1000 x 0.3
        ("wallmaze", {"scale_threshold": True}, 3_000, 3.0),
        ("umaze", {"scale_threshold": True}, 100_000, 25.0),  # 250 x 0.1
        ("pointpush", {"scale_threshold": True}, 2_000_000, 400.0),  # 200 x 2
        ("wallmaze", {"threshold": 40, "scale_threshold": True}, 500_000, 20.0),
        ("umaze", {"threshold": 40}, 500_000, 40.0),
    ],
)
def test_effective_threshold_scales_k_with_the_frame_budget(env, sets, frames, expected) -> None:
    config = cfg.resolve(
        set_data={"coverage": sets},
        flag_data={"env": {"name": env}, "schedule": {"frames": frames}},
    )
    assert effective_threshold(config, env) == pytest.approx(expected)
    assert effective_threshold(config, env, frames) == pytest.approx(expected)


def test_coverage_config_is_validated_and_round_trips_through_toml() -> None:
    import tomllib

    config = cfg.resolve(set_data={"coverage": {"threshold": 300, "scale_threshold": True}})
    again = cfg.RunConfig.model_validate(tomllib.loads(config.to_toml()))
    assert again.coverage == CoverageConfig(threshold=300, scale_threshold=True)
    for bad in ({"threshold": 0}, {"thresh": 5}, {"scale_threshold": "yes"}):
        with pytest.raises(UserError, match="coverage"):
            cfg.resolve(set_data={"coverage": bad})


# --------------------------------------------------------------------------- budgets


@pytest.mark.parametrize(
    ("text", "budgets"),
    [
        ("5..50", [5, 10, 15, 20, 25, 30, 35, 40, 45, 50]),
        ("5..50:10", [5, 15, 25, 35, 45]),
        ("10..30:10", [10, 20, 30]),
        ("5..5", [5]),
        ("5,20,50", [5, 20, 50]),
        (" 50, 5 ,20", [5, 20, 50]),
        ("7", [7]),
    ],
)
def test_parse_budgets(text, budgets) -> None:
    assert request_.parse_budgets(text) == budgets


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("50..5", "reversed"),
        ("", "empty"),
        ("..", "empty part"),
        ("5..", "empty part"),
        ("0..50", "0 is not allowed"),
        ("5..50:0", "step of 0"),
        ("0", "0 is not allowed"),
        ("5,0", "0 is not allowed"),
        ("5.5..10", "not a whole-number"),
        ("5..10.5", "not a whole-number"),
        ("-5..10", "not a whole-number"),
        ("5,x", "'x' is not a whole-number"),
        ("5,,10", "empty part"),
        ("5,20,5", "more than once"),
        ("5:10", "needs a range"),
        ("5...50", "not a whole-number"),
    ],
)
def test_bad_budgets_are_user_errors(text, why) -> None:
    with pytest.raises(UserError, match=why) as err:
        request_.parse_budgets(text)
    assert "\n" not in str(err.value)


def test_parse_explorers() -> None:
    labels = [c.label for c in request_.parse_explorers(request_.default_explorers())]
    assert labels == ["et-greedy:env", "et-greedy:buffer", "ez-greedy"]
    for bad, why in (
        ("et-greedy:model", "Did you mean"),
        ("ez-greedy,ez-greedy", "twice"),
        ("", "empty"),
        ("gaussian", "not an explorer"),
    ):
        with pytest.raises(UserError, match=why):
            request_.parse_explorers(bad)


# --------------------------------------------------------------------------- trial configs


def plan_of(**overrides) -> exp.CoveragePlan:
    values = {
        "env": "wallmaze",
        "budgets": [5, 20],
        "explorers": request_.parse_explorers(request_.default_explorers()),
        "frames": 3000,
        "seeds": 1,
        "pure": True,
        "scale_threshold": False,
    }
    values.update(overrides)
    return exp.CoveragePlan(**values)


def config_of(plan: exp.CoveragePlan, label: str, budget: int, seed: int, sets=()):
    """One trial's config, as the plan path (``plan.trial_config``) makes it."""
    from etgl_cli.experiments import plan as planning

    set_data = planning.parse_sets(list(sets), "coverage", plan.owned_keys())
    arm = next(a for a in plan.arms() if a.labels == {"explorer": label, "budget": budget})
    return planning.trial_config(plan, arm, seed, set_data)


def test_trial_configs_set_the_budget_and_the_pure_protocol() -> None:
    plan = plan_of()
    model = config_of(plan, "et-greedy:env", 20, 2)
    assert model.preset == "etgl-model" and model.seed == 2
    assert model.explorer["name"] == "et-greedy" and model.explorer["model"] == "env"
    assert model.explorer["budget"] == 20
    assert (model.explorer["epsilon"], model.explorer["decay"], model.explorer["floor"]) == (
        1.0,
        1.0,
        1.0,
    )
    schedule = model.schedule
    assert schedule.frames == 3000 and schedule.warmup == 3000
    assert schedule.updates_per_episode == 0 and schedule.update_every is None
    assert schedule.warmup_acting == "explorer"
    assert schedule.eval_every == 300 and schedule.eval_episodes == 1
    # nothing reads the buffer: it keeps a few episodes, not 5e5 transitions
    assert model.buffer["beta_capacity"] == model.buffer["e_capacity"] == 5_000
    mine = config_of(plan, "et-greedy:env", 20, 2, ["buffer.e_capacity=700"])
    assert mine.buffer["e_capacity"] == 700 and mine.buffer["beta_capacity"] == 5_000
    buffer = config_of(plan, "et-greedy:buffer", 5, 0)
    assert buffer.preset == "etgl-buffer" and buffer.explorer["model"] == "buffer"
    assert buffer.explorer["budget"] == 5
    ez = config_of(plan, "ez-greedy", 5, 0)
    # the ETGL agent of etgl-model with epsilon_z-greedy: same buffer, returns and updates
    assert ez.preset == "etgl-model" and ez.explorer["name"] == "ez-greedy"
    assert ez.explorer["budget"] == 5 and ez.explorer["epsilon"] == 1.0
    assert (ez.buffer, ez.returns, ez.algo) == (model.buffer, model.returns, model.algo)


def test_thesis_protocol_keeps_the_presets_learning_schedule() -> None:
    plan = plan_of(pure=False, frames=1_000_000, budgets=[30])
    config = config_of(plan, "et-greedy:env", 30, 0, ["coverage.threshold=7"])
    preset = cfg.resolve(file_data={"preset": "etgl-model"})
    assert config.explorer["budget"] == 30
    assert config.explorer["decay"] == preset.explorer["decay"]
    assert config.schedule.warmup == preset.schedule.warmup
    assert config.schedule.updates_per_episode == preset.schedule.updates_per_episode
    assert config.schedule.eval_every == 100_000 and config.coverage.threshold == 7
    assert config.buffer == preset.buffer


@pytest.mark.parametrize(
    ("item", "flag"),
    [("explorer.budget=3", "--budget"), ("seed=3", "--seeds"), ("schedule.frames=9", "--frames")],
)
def test_set_may_not_change_what_the_command_sets(item, flag) -> None:
    from etgl_cli.experiments.plan import parse_sets

    def parsed(items: list[str], pure: bool):
        return parse_sets(items, "coverage", plan_of(pure=pure).owned_keys())

    with pytest.raises(UserError, match=flag):
        parsed([item], pure=False)
    with pytest.raises(UserError, match="--pure"):
        parsed(["explorer.decay=0.5"], pure=True)
    assert parsed(["explorer.decay=0.5"], pure=False) == {"explorer": {"decay": 0.5}}


def test_trial_ids_are_readable_and_filesystem_safe() -> None:
    from etgl_cli.experiments.sweep import trial_id

    ids = [trial_id(*arm.id_parts, "s0") for arm in plan_of().arms()]
    assert ids[:2] == ["et-greedy-env_N05_s0", "et-greedy-env_N20_s0"]
    wide = plan_of(budgets=[5, 50, 100]).arms()
    assert trial_id(*wide[-1].id_parts, "s2") == "ez-greedy_N100_s2"
    assert trial_id(*wide[0].id_parts, "s2") == "et-greedy-env_N005_s2"


def reference_trials(
    env: str,
    budgets: list[int],
    labels: list[str],
    frames: int,
    seeds: int,
    pure: bool,
    scale: bool,
    sets: list[str],
) -> list:
    """The trials of the built-in catalogue as etgl coverage planned them before its plan
    went through plan.py (its own trial_config, written out): the column's preset and
    explorer, then --set, then the command's flags (the budget, --pure's epsilon = 1 and no
    update, evaluation every frames / 10), and --pure's small buffers unless --set sized one."""
    from etgl_cli.experiments.sweep import trial_id
    from etgl_cli.experiments.sweep_trials import TrialSpec

    set_data = cfg.parse_set(sets)
    user_schedule, user_buffer = set_data.get("schedule", {}), set_data.get("buffer", {})
    width = len(str(max(budgets)))
    trials = []
    for label in labels:
        choice = installed().explorers[label]
        base = {"preset": choice.preset}
        if choice.explorer is not None:
            base["explorer"] = {"name": choice.explorer}
        for budget, seed in ((b, s) for b in budgets for s in range(seeds)):
            explorer, schedule = {"budget": budget}, {"frames": frames}
            if "eval_every" not in user_schedule:
                schedule["eval_every"] = max(1, frames // 10)
            if pure:
                explorer |= {"epsilon": 1.0, "decay": 1.0, "floor": 1.0}
                schedule |= {"warmup": frames, "updates_per_episode": 0, "update_every": None}
                schedule["warmup_acting"] = "explorer"
                if "eval_episodes" not in user_schedule:
                    schedule["eval_episodes"] = 1
            flags = {"env": {"name": env}, "seed": seed, "explorer": explorer}
            flags["schedule"] = schedule
            if scale:
                flags["coverage"] = {"scale_threshold": True}
            config = cfg.resolve(file_data=base, set_data=set_data, flag_data=flags)
            small = {
                k: exp.PURE_BUFFER_CAPACITY
                for k, v in config.buffer.items()
                if (k == "capacity" or k.endswith("_capacity"))
                and isinstance(v, int)
                and k not in user_buffer
            }
            if pure and small:
                flags["buffer"] = small
                config = cfg.resolve(file_data=base, set_data=set_data, flag_data=flags)
            ident = trial_id(label, f"N{budget:0{width}d}", f"s{seed}")
            trials.append(
                TrialSpec(ident, config, {"explorer": label, "budget": budget, "seed": seed})
            )
    return trials


@pytest.mark.parametrize(
    ("env", "budgets", "labels", "frames", "seeds", "pure", "scale", "sets"),
    [
        (
            "wallmaze",
            [5, 20],
            ["et-greedy:env", "et-greedy:buffer", "ez-greedy"],
            3000,
            2,
            True,
            False,
            [],
        ),
        (
            "umaze",
            [5, 10, 50],
            ["ez-greedy", "et-greedy:env"],
            1_000_000,
            1,
            False,
            True,
            ["coverage.threshold=7"],
        ),
        (
            "wallmaze",
            [7, 100],
            ["et-greedy:realtime", "ez-greedy"],
            5000,
            1,
            True,
            False,
            ["buffer.e_capacity=700", "schedule.eval_episodes=3", "schedule.eval_every=1000"],
        ),
    ],
)
def test_the_plan_path_makes_the_trials_coverage_always_made(
    env, budgets, labels, frames, seeds, pure, scale, sets
) -> None:
    # Coverage plans through plan.py with the explorers' own declarations; for the built-in
    # catalogue its trials (ids, labels, configs, their order, so the sweep folder's hash)
    # are the ones its own planner made.
    from etgl_cli.experiments.plan import build_trials
    from etgl_cli.experiments.sweep import default_sweep_dir

    plan = exp.CoveragePlan(
        env, budgets, request_.parse_explorers(",".join(labels)), frames, seeds, pure, scale, sets
    )
    made = build_trials(plan)
    expected = reference_trials(env, budgets, labels, frames, seeds, pure, scale, sets)
    assert [(t.id, t.labels) for t in made] == [(t.id, t.labels) for t in expected]
    for ours, theirs in zip(made, expected, strict=True):
        assert ours.config.model_dump(mode="json") == theirs.config.model_dump(mode="json")
    name = f"coverage-{env}"
    assert default_sweep_dir(name, made) == default_sweep_dir(name, expected)


# --------------------------------------------------------------------------- bootstrap


def test_bootstrap_of_equal_samples_has_zero_width() -> None:
    assert cov_report.bootstrap_ci([0.4, 0.4, 0.4]) == (pytest.approx(0.4),) * 3
    assert cov_report.bootstrap_ci([0.7]) == (0.7, 0.7, 0.7)


def test_bootstrap_of_two_samples_matches_the_enumerated_distribution() -> None:
    # Resamples of [0, 1] (2 draws with replacement): mean 0 w.p. 1/4, 0.5 w.p. 1/2, 1 w.p. 1/4.
    # The 2.5% / 97.5% quantiles fall inside the outer atoms: (0, 1); the 30% / 70% quantiles
    # (confidence 0.4) fall inside the middle atom: (0.5, 0.5).
    assert cov_report.bootstrap_ci([0.0, 1.0]) == (0.5, 0.0, 1.0)
    assert cov_report.bootstrap_ci([0.0, 1.0], confidence=0.4) == (0.5, 0.5, 0.5)
    # 3 samples [0, 0, 1]: mean 1/3; P(resampled mean = 0) = (2/3)^3 = 0.296 > 2.5%, and
    # P(mean = 1) = 1/27 = 0.037 > 2.5%, so the 95% interval is (0, 1).
    mean, low, high = cov_report.bootstrap_ci([0.0, 0.0, 1.0])
    assert (mean, low, high) == (pytest.approx(1 / 3), 0.0, 1.0)


def test_bootstrap_is_deterministic_and_brackets_the_mean() -> None:
    samples = [0.31, 0.52, 0.44, 0.61, 0.38]
    first = cov_report.bootstrap_ci(samples)
    assert first == cov_report.bootstrap_ci(samples)
    mean, low, high = first
    assert low < mean < high and min(samples) <= low and high <= max(samples)


def test_coverage_bootstraps_with_the_reports_resampling() -> None:
    # One bootstrap (stats.py): below 4 runs the IQM drops nothing, so the report's IQM
    # interval (numpy backend) and coverage's mean interval are one statistic over the same
    # draws and must agree to the last bit.
    from etgl_cli.experiments.stats import iqm_intervals, mean_intervals

    for samples in ([0.31, 0.52], [0.31, 0.52, 0.44], [0.1, 0.1, 0.9]):
        ours = mean_intervals(samples, reps=10_000)
        assert ours == iqm_intervals(samples, reps=10_000, backend="numpy")
        interval = ours[0]
        assert cov_report.bootstrap_ci(samples) == (interval.point, interval.low, interval.high)


# --------------------------------------------------------------------------- thesis data


def test_thesis_table_holds_every_cell_of_table_5_6() -> None:
    for env in ("wallmaze", "umaze", "pointpush"):
        for explorer in ("ez-greedy", "et-greedy:env", "et-greedy:buffer"):
            column = installed().reference[env][explorer]
            assert sorted(column) == list(range(5, 55, 5))
    assert cov_report.thesis_value("wallmaze", "ez-greedy", 20) == 0.30
    assert cov_report.thesis_value("wallmaze", "et-greedy:env", 15) == 0.65
    assert cov_report.thesis_value("umaze", "et-greedy:buffer", 40) == 0.70
    assert cov_report.thesis_value("pointpush", "et-greedy:env", 50) == 0.73
    assert cov_report.thesis_value("wallmaze-s1", "ez-greedy", 20) is None
    assert cov_report.thesis_value("wallmaze", "et-greedy:realtime", 20) is None


# --------------------------------------------------------------------------- reports


def test_trial_coverage_reads_a_run_folder(tmp_path: Path) -> None:
    visits = np.zeros((4, 3))
    visits[0, 0], visits[1, 1], visits[2, 2] = 3.0, 2.0, 1.0
    visits[3, 0] = 99.0  # not free
    np.save(tmp_path / "visits.npy", visits)
    (tmp_path / "metrics.csv").write_text(
        "frames,eval_success,coverage\n1000,0.0,0.0\n2000,0.0,0.0909\n2003,0.0,0.0909\n"
    )
    plan = plan_of(frames=2000, scale_threshold=True)
    config = config_of(plan, "et-greedy:env", 5, 1)
    labels = {"explorer": "et-greedy:env", "budget": 5, "seed": 1}
    found = cov_report.trial_coverage("wallmaze", FREE, labels, config, tmp_path, {"frames": 2003})
    # K = 1000 x 2000 / 1e6 = 2 visits: (0, 0) and (1, 1) pass, of 11 free cells
    assert found.threshold == 2.0
    assert found.coverage == pytest.approx(2 / 11)
    assert (found.explorer, found.budget, found.seed, found.frames) == ("et-greedy:env", 5, 1, 2003)
    assert found.curve == [(1000, 0.0), (2000, 0.0909), (2003, 0.0909)]


def fake_results(plan: exp.CoveragePlan, spec: CoverageSpec) -> list[cov_report.TrialCoverage]:
    out = []
    for k, choice in enumerate(plan.explorers):
        for budget in plan.budgets:
            for seed in range(plan.seeds):
                visits = np.full(spec.free.shape, float(10 * (k + seed + 1)))
                value = coverage_of(visits, spec.free, 20.0)
                curve = [(1000, value / 2), (2000, value)]
                out.append(
                    cov_report.TrialCoverage(
                        choice.label, budget, seed, 2000, 20.0, value, visits, curve
                    )
                )
    return out


def test_reports_hold_the_table_and_say_how_they_were_made(tmp_path: Path) -> None:
    from etgl_plugins.envs.wallmaze.env import WallMaze

    env = WallMaze()
    spec = env.coverage_spec()
    plan = plan_of(seeds=2, budgets=[5, 20])
    results = fake_results(plan, spec)
    cells = cov_report.summarise(results)
    ctx = cov_report.ReportContext(plan, spec, 20.0, "K = 20 (test)")
    coverage_figures.write_reports(tmp_path, ctx, env, results, cells, [], 20)
    with open(tmp_path / "coverage.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == cov_report.CSV_COLUMNS
    assert len(rows) == 3 * 2 * 2
    assert {r["explorer"] for r in rows} == {"et-greedy:env", "et-greedy:buffer", "ez-greedy"}
    # explorer 0 seeds see 10 and 20 visits per cell: coverage 0 and 1 at K = 20
    first = [r for r in rows if r["explorer"] == "et-greedy:env" and r["budget"] == "5"]
    assert [float(r["coverage"]) for r in first] == [0.0, 1.0]
    assert cells[("et-greedy:env", 5)].mean == 0.5
    md = (tmp_path / "coverage.md").read_text()
    assert "| 20 | 0.50 [0.00, 1.00] | 0.83 |" in md  # ours, then the thesis's 0.83
    for fact in ("protocol: pure", "frames: 3,000", "seeds: 2", "K = 20", "bootstrap", "--pure"):
        assert fact in md
    for name in ("coverage.png", "coverage_curves.png", "coverage_visits.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------------- the command


def invoke(args: list[str]):
    from typer.testing import CliRunner

    from etgl_cli.cli import app

    return CliRunner().invoke(app, args)


# coverage.csv of the end-to-end run below as etgl coverage wrote it before its plan went
# through plan.py (so every trial's config, seed and numbers are the same since).
PINNED_CSV = """env,explorer,budget,seed,frames,K,coverage
wallmaze,et-greedy:buffer,5,0,3000,3,0.042500
wallmaze,et-greedy:buffer,10,0,3000,3,0.057500
wallmaze,et-greedy:env,5,0,3000,3,0.710000
wallmaze,et-greedy:env,10,0,3000,3,0.792500
wallmaze,ez-greedy,5,0,3000,3,0.460000
wallmaze,ez-greedy,10,0,3000,3,0.360000
"""


def test_etgl_coverage_pure_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "cov"
    args = ["coverage", "--env", "wallmaze", "--budget", "5,10", "--pure", "--frames", "3000"]
    args += ["--n-seeds", "1", "--scale-threshold", "--workers", "1", "--out", str(out)]
    result = invoke(args)
    assert result.exit_code == 0, result.output
    assert (out / "coverage.csv").read_text() == PINNED_CSV  # (newlines read as \n)
    with open(out / "coverage.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == cov_report.CSV_COLUMNS
    for row in rows:
        assert row["env"] == "wallmaze" and row["seed"] == "0" and row["K"] == "3"
        assert int(row["frames"]) >= 3000
        trial = out / "trials" / f"{row['explorer'].replace(':', '-')}_N{int(row['budget']):02d}_s0"
        visits = np.load(trial / "visits.npy")
        assert visits.shape == (20, 20) and visits.sum() == int(row["frames"])
        curve = cov_report.read_curve(trial / "metrics.csv")
        assert len(curve) == 10 and curve[-1][0] == int(row["frames"])
    md = (out / "coverage.md").read_text()
    assert "| 5 |" in md and "| 10 |" in md and "protocol: pure" in md
    for name in ("coverage.png", "coverage_curves.png", "coverage_visits.png", "sweep.json"):
        assert (out / name).is_file()
    # the same command again: every trial is reused, the table is rebuilt identically
    again = invoke(args)
    assert again.exit_code == 0, again.output
    with open(out / "coverage.csv", newline="") as handle:
        assert list(csv.DictReader(handle)) == rows


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--budget", "50..5"], "reversed"),
        (["--budget", "5..50:0"], "step of 0"),
        (["--budget", "2.5"], "whole-number"),
        (["--explorers", "et-greedy:env,gaussian"], "not an explorer"),
        (["--env", "nosuchenv"], "Unknown environment"),
        (["--set", "explorer.budget=7"], "--budget"),
        (["--explorers", "et-greedy:realtime", "--env", "pointpush"], "reversible"),
        (["--executor", "dask"], "'dask' is not one of"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path, args, message) -> None:
    out = tmp_path / "cov"
    result = invoke(["coverage", "--pure", "--frames", "1000", "--out", str(out), *args])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not out.exists()


def test_env_without_a_coverage_spec_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("gymnasium_robotics")
    out = tmp_path / "cov"
    args = ["coverage", "--env", "gym:PointMaze_UMaze-v3", "--explorers", "ez-greedy"]
    result = invoke([*args, "--pure", "--frames", "1000", "--out", str(out)])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "has no coverage_spec" in text and "wallmaze" in text and "umaze" in text
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "budgets"),
    [("1..100000:1", 100_000), ("1..100000000", 20_000_000), (",".join(["7"] * 299), 299)],
)
def test_a_huge_budget_plan_is_refused_at_once_with_its_size(text, budgets) -> None:
    import time

    start = time.perf_counter()
    with pytest.raises(UserError, match="a coverage plan takes at most 200 budgets") as err:
        request_.parse_budgets(text, trials_per_budget=9, frames=1_000_000)
    assert time.perf_counter() - start < 1.0  # sized before it is built (it took 18 s)
    message = str(err.value)
    assert f"{budgets:,} budgets, {budgets * 9:,} trials" in message
    assert "CPU-hours" in message and len(message) < 400


def test_a_plugins_catalogue_adds_explorers_and_reference_values(monkeypatch) -> None:
    # Catalogues come from the etgl.coverage entry points; a user's own is merged with the
    # built-in one: its explorer becomes a choice, its reference values show beside its env.
    import importlib.metadata
    from types import SimpleNamespace

    from etgl_cli.experiments import catalogue

    mine = catalogue.CoverageCatalogue(
        explorers=[catalogue.ExplorerChoice("my-explorer", "etgl-model", "gaussian", "mine")],
        reference={"two-rooms": {"my-explorer": {10: 0.5}}},
        reference_source="my paper, Table 1",
    )
    real = importlib.metadata.entry_points(group="etgl.coverage")
    fake = [*real, SimpleNamespace(name="zz-mine", load=lambda: mine)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: fake)
    catalogue.installed.cache_clear()
    try:
        found = catalogue.installed()
        assert "my-explorer" in found.explorers and "et-greedy:env" in found.explorers
        assert [c.label for c in request_.parse_explorers("my-explorer,ez-greedy")] == [
            "my-explorer",
            "ez-greedy",
        ]
        assert cov_report.thesis_value("two-rooms", "my-explorer", 10) == 0.5
        assert found.sources["two-rooms"] == "my paper, Table 1"
        assert request_.default_explorers() == "et-greedy:env,et-greedy:buffer,ez-greedy"
    finally:
        catalogue.installed.cache_clear()
