"""Wall-maze: layout, leak-free sliding dynamics, Gymnasium API, goals and model access."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pydantic
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import etgl_plugins.envs  # noqa: F401  (registers the gymnasium ids)
from etgl_cli.protocols import CoverageSpec, GoalEnv, ModelAccess, env_capabilities
from etgl_plugins.envs.wallmaze import dynamics, layout
from etgl_plugins.envs.wallmaze.env import MAX_ACTION, WallMaze, WallMazeS1, WallMazeS2

VARIANTS = [WallMaze, WallMazeS1, WallMazeS2]
IDS = {
    WallMaze: "etgl_plugins.envs:etgl/WallMaze-v0",
    WallMazeS1: "etgl_plugins.envs:etgl/WallMazeS1-v0",
    WallMazeS2: "etgl_plugins.envs:etgl/WallMazeS2-v0",
}
SPEC_LAYOUT = Path(__file__).resolve().parents[2] / "shared" / "spec" / "wallmaze.txt"
A = MAX_ACTION


@pytest.fixture(scope="module")
def maze() -> WallMaze:
    return WallMaze()


class ConstRng:
    """A stand-in generator whose every draw is ``u`` (the push-back is then 0.01 u)."""

    def __init__(self, u: float) -> None:
        self.u = u

    def random(self, size=None):
        return self.u if size is None else np.full(size, self.u)


def copy_rng(rng: np.random.Generator) -> np.random.Generator:
    twin = np.random.Generator(type(rng.bit_generator)())
    twin.bit_generator.state = rng.bit_generator.state
    return twin


# --------------------------------------------------------------------------- an independent checker


def wall_between(walls: frozenset, cell: tuple[int, int], other: tuple[int, int]) -> bool:
    """Whether the unit segment between two 4-neighbouring cells is in ``walls``."""
    (i, j), (p, q) = cell, other
    assert abs(i - p) + abs(j - q) == 1
    if i != p:
        x = max(i, p) - 0.5
        return ((x, x), (j - 0.5, j + 0.5)) in walls
    y = max(j, q) - 0.5
    return ((i - 0.5, i + 0.5), (y, y)) in walls


def on_line(v: float) -> bool:
    return v - math.floor(v) == 0.5


def crosses_wall(walls: frozenset, p0, p1, tol: float = 1e-9) -> bool:
    """Whether the straight segment p0 -> p1 crosses a wall away from its end points."""
    for (x0, x1), (y0, y1) in walls:
        if x0 == x1:  # vertical wall at x = x0, y in [y0, y1]
            if (p0[0] - x0) * (p1[0] - x0) < 0:
                t = (x0 - p0[0]) / (p1[0] - p0[0])
                yc = p0[1] + t * (p1[1] - p0[1])
                if y0 + tol < yc < y1 - tol:
                    return True
        elif (p0[1] - y0) * (p1[1] - y0) < 0:
            t = (y0 - p0[1]) / (p1[1] - p0[1])
            xc = p0[0] + t * (p1[0] - p0[0])
            if x0 + tol < xc < x1 - tol:
                return True
    return False


def assert_legal_move(walls: frozenset, p0, action, p1) -> None:
    """A move p0 -(action)-> p1 stays in the maze, off the grid lines, and passes no wall.

    Independent of the implementation: it uses only the wall segments and the geometry of a
    move (at most one grid line per axis, in the direction of the action; a cell change on
    both axes means both crossings were open, in the order of the straight motion).
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -A, A)
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    assert np.all(np.isfinite(p1))
    assert np.all((p1 > -0.5) & (p1 < 9.5)), f"left the maze: {p1}"
    for v in (*p1.tolist(), *p1.astype(np.float32).astype(np.float64).tolist()):
        assert not on_line(v), f"rests on a grid line: {p1}"
    c0 = np.rint(p0).astype(int)
    c1 = np.rint(p1).astype(int)
    dc = c1 - c0
    for axis in range(2):
        assert dc[axis] in (0, int(np.sign(a[axis]))), (p0, a, p1)
        if a[axis] == 0.0:
            assert abs(p1[axis] - p0[axis]) <= 2 * dynamics.MARGIN
        else:  # never further than the action, never back by more than a push-back
            along = (p1[axis] - p0[axis]) * np.sign(a[axis])
            assert (
                -dynamics.PUSH_BACK - 2 * dynamics.MARGIN
                <= along
                <= abs(a[axis]) + 2 * dynamics.MARGIN
            )
    start, end = tuple(c0.tolist()), tuple(c1.tolist())
    if abs(dc).sum() == 1:
        assert not wall_between(walls, start, end), f"passed a wall: {p0} -> {p1}"
    elif abs(dc).sum() == 2:
        via_x = (end[0], start[1])
        via_y = (start[0], end[1])
        open_x = not wall_between(walls, start, via_x) and not wall_between(walls, via_x, end)
        open_y = not wall_between(walls, start, via_y) and not wall_between(walls, via_y, end)
        rx = min((c0[0] + 0.5 * dc[0] - p0[0]) / a[0], 1.0)  # a crossing at the end: r = 1
        ry = min((c0[1] + 0.5 * dc[1] - p0[1]) / a[1], 1.0)
        if abs(rx - ry) <= 1e-9:
            assert open_x or open_y, f"slipped through a corner: {p0} -> {p1}"
        else:
            assert open_x if rx < ry else open_y, f"slipped through a corner: {p0} -> {p1}"
        # both crossings open: the move was free
        assert np.all(np.abs(p1 - (p0 + a)) <= 2 * dynamics.MARGIN)
    # The straight segment p0 -> p1 stands for the motion unless an end point was moved onto
    # the cell's MARGIN (then it may cut a corner the motion did not; the cell checks hold).
    near = np.abs(np.concatenate([p0, p1]) - np.floor(np.concatenate([p0, p1])) - 0.5)
    if near.min() > 4 * dynamics.MARGIN:
        assert not crosses_wall(walls, p0, p1), f"crossed a wall: {p0} -> {p1}"


def free_path(walls: frozenset, p0, a) -> bool | None:
    """Whether the straight move p0 -> p0 + a meets only open lines (crossings in order).

    A line counts as crossed when the end point p0 + a reaches it, at r = min(r, 1). None
    when two crossings tie (within 1e-9): the order, and so the answer, is then a convention.
    """
    cell = tuple(np.rint(p0).astype(int).tolist())
    events = []
    for axis in range(2):
        if a[axis] != 0.0:
            line = cell[axis] + 0.5 * np.sign(a[axis])
            if (p0[axis] + a[axis] - line) * np.sign(a[axis]) >= 0:  # the end reaches it
                events.append((min((line - p0[axis]) / a[axis], 1.0), axis))
    if len(events) == 2 and abs(events[0][0] - events[1][0]) <= 1e-9:
        return None
    for _, axis in sorted(events):
        nxt = list(cell)
        nxt[axis] += int(np.sign(a[axis]))
        if wall_between(walls, cell, tuple(nxt)):
            return False
        cell = tuple(nxt)
    return True


# --------------------------------------------------------------------------- strategies

EDGE = [dynamics.MARGIN, 1e-12, 1e-9, 1e-6, 1e-3, 0.005, 0.0099]
offsets = st.one_of(
    st.floats(-0.5, 0.5, exclude_min=True, exclude_max=True),
    st.sampled_from(EDGE).flatmap(lambda e: st.sampled_from([0.5 - e, -0.5 + e])),
    st.just(0.0),
)
components = st.one_of(
    st.floats(-1.2, 1.2),
    st.sampled_from([A, -A, 0.0, 1.0, -1.0, 1e-9, -1e-9, 0.5, -0.5]),
)


@st.composite
def positions(draw):
    cell = draw(st.tuples(st.integers(0, 9), st.integers(0, 9)))
    xy = tuple(c + draw(offsets) for c in cell)
    assume(all(-0.5 < v < 9.5 and not on_line(v) for v in xy))
    return xy


@st.composite
def moves(draw):
    """(position, action) pairs, weighted towards the awkward cases."""
    p = draw(positions())
    kind = draw(st.sampled_from(["random", "to_line", "to_corner", "along", "diagonal"]))
    c = np.rint(p)
    if kind == "random":
        a = (draw(components), draw(components))
    elif kind == "to_line":  # end exactly on a grid line on one or both axes
        sx, sy = draw(st.sampled_from([-1, 1])), draw(st.sampled_from([-1, 1]))
        a = [c[0] + 0.5 * sx - p[0], c[1] + 0.5 * sy - p[1]]
        which = draw(st.sampled_from(["x", "y", "both"]))
        if which == "x":
            a[1] = draw(components)
        elif which == "y":
            a[0] = draw(components)
        a = tuple(a)
    elif kind == "to_corner":  # through or into a lattice corner
        sx, sy = draw(st.sampled_from([-1, 1])), draw(st.sampled_from([-1, 1]))
        corner = np.array([c[0] + 0.5 * sx, c[1] + 0.5 * sy])
        scale = draw(st.sampled_from([1.0, 1.0 + 1e-12, 1 - 1e-12, 1.5, 2.0, 10.0]))
        a = tuple(((corner - np.array(p)) * scale).tolist())
    elif kind == "along":  # parallel to a line, maybe with a tiny push into it
        axis = draw(st.integers(0, 1))
        a = [0.0, 0.0]
        a[axis] = draw(components)
        a[1 - axis] = draw(st.sampled_from([0.0, 1e-12, -1e-12, 1e-7, -1e-7]))
        a = tuple(a)
    else:  # maximal diagonal
        a = (A * draw(st.sampled_from([-1, 1])), A * draw(st.sampled_from([-1, 1])))
    return p, a


FAST = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- layout


def border_walls(walls: frozenset) -> list:
    """The walls lying on the maze's border."""
    return [
        ((x0, x1), (y0, y1))
        for (x0, x1), (y0, y1) in walls
        if (x0 == x1 and x0 in (-0.5, 9.5)) or (y0 == y1 and y0 in (-0.5, 9.5))
    ]


def test_layout_counts(maze: WallMaze) -> None:
    assert len(maze.walls) == 121
    assert len(border_walls(maze.walls)) == 40
    # a perfect maze: a spanning tree of the 100 cells
    open_pairs = sum(
        not wall_between(maze.walls, (i, j), (i + di, j + dj))
        for i in range(10)
        for j in range(10)
        for di, dj in ((1, 0), (0, 1))
        if i + di < 10 and j + dj < 10
    )
    assert open_pairs == 99
    assert (maze.cell_distances((0, 0)) >= 0).all()
    assert maze.start_cell == (0, 0) and maze.goal_cell == (9, 9)
    assert maze.shortest_path_moves((0, 0), (9, 9)) == 22
    assert maze.cell_of(maze.config.start) == (0, 0)
    assert maze.cell_of(maze.config.goal) == (9, 9)
    assert np.array_equal(maze.cell_of(np.array([[0.2, 0.4], [8.6, 9.4]])), [[0, 0], [9, 9]])


def test_walls_match_tables(maze: WallMaze) -> None:
    assert layout.wall_segments(maze.vwall, maze.hwall) == maze.walls
    assert maze.vwall.sum() + maze.hwall.sum() == 121
    for i in range(10):
        for j in range(10):
            for nb in maze.neighbours((i, j)):
                assert not wall_between(maze.walls, (i, j), nb)
                assert maze.is_open(nb, (i, j))


@pytest.mark.skipif(not SPEC_LAYOUT.exists(), reason="the shared spec is not beside the project")
def test_embedded_layout_is_the_spec() -> None:
    assert layout.LAYOUT.strip() == SPEC_LAYOUT.read_text().strip()


def test_parse_layout_rejects_garbage() -> None:
    with pytest.raises(ValueError):
        layout.parse_layout("+---+\n| S |\n+---+\n")
    with pytest.raises(ValueError):
        layout.parse_layout(layout.LAYOUT.replace("G", " "))


def test_s1_layout(maze: WallMaze) -> None:
    s1 = WallMazeS1()
    assert maze.walls >= layout.S1_REMOVED_WALLS  # every removed wall was a wall
    assert len(layout.S1_REMOVED_WALLS) == 11
    assert s1.walls == maze.walls - layout.S1_REMOVED_WALLS
    assert len(s1.walls) == 110
    assert len(border_walls(s1.walls)) == 40
    assert s1.shortest_path_moves((0, 0), (9, 9)) == 18
    assert s1.config.start == maze.config.start
    with pytest.raises(ValueError):
        layout.remove_walls(s1.vwall.copy(), s1.hwall.copy(), frozenset({((4.5, 5.5), (6.5, 6.5))}))


def test_s2_start() -> None:
    s2 = WallMazeS2()
    assert s2.config.start == (6.0, 3.0)
    assert WallMazeS2.Config().start == (6.0, 3.0)
    assert s2.cell_of(s2.config.start) == (6, 3)
    assert s2.shortest_path_moves((6, 3), (9, 9)) == 9
    obs, _ = s2.reset(seed=0)
    assert np.allclose(obs["observation"], (6.0, 3.0))


# --------------------------------------------------------------------------- dynamics: examples


def test_free_move(maze: WallMaze) -> None:
    nxt, ag = maze.simulate(np.array([[0.147, 0.4662]]), np.array([[0.3, -0.2]]), ConstRng(0.5))
    assert np.allclose(nxt, [[0.447, 0.2662]], atol=1e-12)
    assert np.array_equal(nxt, ag)


def test_slide_along_a_wall(maze: WallMaze) -> None:
    # cell (1, 0) has a wall above it (y = 0.5); the move meets it at r = 0.4
    p, a = np.array([[1.0, 0.3]]), np.array([[0.4, 0.5]])
    nxt, _ = maze.simulate(p, a, ConstRng(0.5))
    assert np.allclose(nxt, [[1.4, 0.5 - 0.005]], atol=1e-12)  # x kept (1 - r) of its part
    nxt, _ = maze.simulate(p, a, ConstRng(0.0))  # no push-back: still off the line
    assert nxt[0, 1] == 0.5 - dynamics.MARGIN
    stop = WallMaze(max_wall_contacts=0)  # no contacts allowed: stop at the wall
    nxt, _ = stop.simulate(p, a, ConstRng(0.5))
    assert np.allclose(nxt, [[1.16, 0.5 - dynamics.MARGIN]], atol=1e-12)


def test_into_a_corner_two_contacts(maze: WallMaze) -> None:
    maze.reset(seed=0)
    maze.set_state(np.array([0.0, 0.0]))
    _, _, _, _, info = maze.step(np.array([-A, -A], dtype=np.float32))
    state = maze.get_state()
    assert info["wall_contacts"] == 2
    assert np.all(state > -0.5) and np.all(state < -0.49)


def test_crossings_taken_in_order(maze: WallMaze) -> None:
    """A diagonal move takes its crossings in order of r, each from the cell it is in then."""
    walls = maze.walls
    cases = 0
    for i in range(9):
        for j in range(9):
            c, cx, cy, cxy = (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)
            x_path = not wall_between(walls, c, cx) and not wall_between(walls, cx, cxy)
            y_path = not wall_between(walls, c, cy) and not wall_between(walls, cy, cxy)
            if x_path == y_path:
                continue
            cases += 1
            p = np.array([[i + 0.2, j + 0.2]])
            # x crosses first (r_x = 0.3 / 0.5 < r_y = 0.3 / 0.4), then y
            nxt, _ = maze.simulate(p, np.array([[0.5, 0.4]]), ConstRng(0.5))
            if not wall_between(walls, c, cx):  # into cx, then the y line from cx
                want = cxy if x_path else cx
            else:  # a contact, then a slide along y from c
                want = c if wall_between(walls, c, cy) else cy
            assert maze.cell_of(nxt[0]) == want, (c, "x first")
            # y crosses first
            nxt, _ = maze.simulate(p, np.array([[0.4, 0.5]]), ConstRng(0.5))
            if not wall_between(walls, c, cy):
                want = cxy if y_path else cy
            else:
                want = c if wall_between(walls, c, cx) else cx
            assert maze.cell_of(nxt[0]) == want, (c, "y first")
    assert cases > 10


def test_out_of_range_actions_are_clipped(maze: WallMaze) -> None:
    p = np.array([[4.0, 4.0]])
    a, b = (
        maze.simulate(p, np.array([[5.0, -5.0]]), ConstRng(0.5))[0],
        maze.simulate(p, np.array([[A, -A]]), ConstRng(0.5))[0],
    )
    assert np.array_equal(a, b)
    with pytest.raises(ValueError):
        maze.simulate(p, np.array([[np.nan, 0.0]]), ConstRng(0.5))


# --------------------------------------------------------------------------- dynamics: properties


def reference_move(walls, p, a, rng, max_contacts=3):
    """The spec's dynamics, written out scalar and recursively (no margin)."""
    x, y = p
    dx, dy = np.clip(a, -A, A)
    cell = [round(x), round(y)]
    for contacts in range(max_contacts + 1):
        events = []
        for axis, (q, d) in enumerate(((x, dx), (y, dy))):
            if d != 0.0:
                line = cell[axis] + 0.5 * np.sign(d)
                r = (line - q) / d
                if 0.0 < r <= 1.0:
                    events.append((r, axis, line))
        blocked = None
        for r, axis, line in sorted(events):
            nxt = list(cell)
            nxt[axis] += int(np.sign((dx, dy)[axis]))
            if wall_between(walls, tuple(cell), tuple(nxt)):
                blocked = (r, axis, line)
                break
            cell = nxt
        if blocked is None:
            return x + dx, y + dy
        r, axis, line = blocked
        if contacts == max_contacts:
            return (line, y + r * dy) if axis == 0 else (x + r * dx, line)
        rho = 0.01 * rng.random()
        if axis == 0:
            x, y, dx, dy = line - np.sign(dx) * rho, y + r * dy, 0.0, (1 - r) * dy
        else:
            x, y, dx, dy = x + r * dx, line - np.sign(dy) * rho, (1 - r) * dx, 0.0
    return x, y


def test_matches_reference_model(maze: WallMaze) -> None:
    rng = np.random.default_rng(7)
    for _ in range(3000):
        p = rng.uniform(-0.45, 9.45, 2)
        a = rng.uniform(-1.1, 1.1, 2)
        seed = int(rng.integers(1 << 30))
        got = maze.simulate(p[None], a[None], np.random.default_rng(seed))[0][0]
        want = reference_move(maze.walls, p, a, np.random.default_rng(seed))
        assert np.allclose(got, want, atol=1e-5, rtol=0), (p, a, got, want)


@FAST
@given(moves(), st.integers(0, 2**32 - 1))
def test_a_move_never_passes_a_wall(maze: WallMaze, move, seed) -> None:
    p, a = move
    nxt, _ = maze.simulate(np.array([p]), np.array([a]), np.random.default_rng(seed))
    assert_legal_move(maze.walls, p, a, nxt[0])
    if free_path(maze.walls, p, np.clip(a, -A, A)) is True:
        assert np.all(np.abs(nxt[0] - (np.array(p) + np.clip(a, -A, A))) <= 2 * dynamics.MARGIN)


@FAST
@given(moves(), st.sampled_from([0.0, 1e-9, 0.5, 0.999999]))
def test_never_passes_a_wall_even_without_push_back(maze: WallMaze, move, u) -> None:
    p, a = move
    for env in (maze, WallMazeS1()):
        nxt, _ = env.simulate(np.array([p]), np.array([a]), ConstRng(u))
        assert_legal_move(env.walls, p, a, nxt[0])


@settings(max_examples=150, deadline=None)
@given(st.lists(moves(), min_size=2, max_size=12), st.sampled_from([0.0, 0.3, 0.999999]))
def test_batch_and_single_paths_agree_exactly(maze: WallMaze, batch, u) -> None:
    states = np.array([p for p, _ in batch])
    actions = np.array([a for _, a in batch])
    together, _ = maze.simulate(states, actions, ConstRng(u))  # the vectorised path
    for k, (p, a) in enumerate(batch):
        alone, _ = maze.simulate(np.array([p]), np.array([a]), ConstRng(u))  # the scalar path
        assert np.array_equal(alone[0], together[k])
        assert_legal_move(maze.walls, p, a, together[k])


@FAST
@given(moves(), st.integers(0, 2**32 - 1))
def test_scalar_and_vector_code_agree_for_one_point(maze: WallMaze, move, seed) -> None:
    p, a = move
    a = np.clip(a, -A, A)
    vec, vc = dynamics.move_points(
        np.array([p]), a[None], np.random.default_rng(seed), maze._table, maze._max_contacts
    )
    x, y, c = dynamics.move_point(
        *p, *a.tolist(), np.random.default_rng(seed), maze._table_list, maze._max_contacts
    )
    assert vec[0, 0] == x and vec[0, 1] == y and vc[0] == c


def test_long_random_walks_stay_legal() -> None:
    for env in (WallMaze(), WallMazeS1()):
        rng = np.random.default_rng(3)
        n = 400
        pos = np.tile(np.array(env.config.start), (n, 1))
        seen = set()
        for t in range(250):
            if t % 100 == 0:
                pos = np.tile(np.array(env.config.start), (n, 1))  # new episodes
            acts = rng.uniform(-1.0, 1.0, (n, 2))
            acts[: n // 4] = A * np.sign(acts[: n // 4])  # a quarter at full diagonal speed
            nxt, _ = env.simulate(pos, acts, rng)
            assert np.all((nxt > -0.5) & (nxt < 9.5))
            assert not np.any(nxt - np.floor(nxt) == 0.5)
            if t % 25 == 0:
                for k in range(0, n, 7):
                    assert_legal_move(env.walls, pos[k], acts[k], nxt[k])
            seen.update(map(tuple, np.rint(nxt).astype(int).tolist()))
            pos = nxt
        assert len(seen) > 20  # the walks do get around


def test_real_episodes_stay_legal() -> None:
    env = WallMaze()
    contacts = 0
    for episode in range(15):
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            before = env.get_state()
            action = env.action_space.sample() * 1.1
            obs, _, term, trunc, info = env.step(action)
            assert_legal_move(env.walls, before, action, env.get_state())
            assert env.observation_space.contains(obs)
            contacts += info["wall_contacts"]
            done = term or trunc
    assert contacts > 0


# --------------------------------------------------------------------------- gymnasium API


@pytest.mark.parametrize("cls", VARIANTS)
def test_check_env(cls) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. "the action space is not normalised"
        check_env(cls())
        check_env(cls(render_mode="rgb_array"))
        made = gymnasium.make(IDS[cls])
        assert isinstance(made.unwrapped, cls)
        check_env(made.unwrapped)
        check_env(made)  # through the wrappers gymnasium.make adds
        made.close()


@pytest.mark.parametrize("cls", VARIANTS)
def test_spaces_and_make_overrides(cls) -> None:
    env = gymnasium.make(IDS[cls], max_steps=50)
    assert env.unwrapped.config.max_steps == 50
    obs_space = env.observation_space
    assert set(obs_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    for space in obs_space.spaces.values():
        assert space.shape == (2,) and space.dtype == np.float32
        assert np.all(space.low == -0.5) and np.all(space.high == 9.5)
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert np.allclose(env.action_space.low, -A) and np.allclose(env.action_space.high, A)
    obs, info = env.reset(seed=1)
    assert obs["desired_goal"].tolist() == pytest.approx([8.8503, 9.1610], abs=1e-6)
    assert info["is_success"] is False
    env.close()


def test_config_contract() -> None:
    for cls in VARIANTS:
        assert issubclass(cls.Config, pydantic.BaseModel)
        assert cls.Config.model_config.get("extra") == "forbid"
        for name, field in cls.Config.model_fields.items():
            assert field.description, name
        assert cls.__doc__.strip().splitlines()[0]
        assert isinstance(cls.source, str) and cls.source
        assert cls.reversible is True
    assert WallMaze.Config is not WallMazeS1.Config is not WallMazeS2.Config
    cfg = WallMaze.Config()
    assert cfg.max_steps == 100 and cfg.goal_threshold == 0.15 and cfg.max_wall_contacts == 3
    assert cfg.start == (0.1470, 0.4662) and cfg.goal == (8.8503, 9.1610)
    assert WallMazeS1.removed_walls == layout.S1_REMOVED_WALLS and not WallMaze.removed_walls
    with pytest.raises(pydantic.ValidationError):
        WallMaze(max_stepz=3)
    with pytest.raises(pydantic.ValidationError):
        WallMaze(max_steps=0)
    with pytest.raises(pydantic.ValidationError):
        WallMaze(start=(0.5, 0.2))  # on a grid line
    with pytest.raises(pydantic.ValidationError):
        WallMaze(goal=(10.0, 0.0))
    env = WallMaze(WallMaze.Config(max_steps=7), goal_threshold=0.3)
    assert env.config.max_steps == 7 and env.config.goal_threshold == 0.3
    assert WallMazeS2({"max_steps": 9}).config.start == (6.0, 3.0)


def test_capabilities_and_coverage(maze: WallMaze) -> None:
    assert isinstance(maze, GoalEnv) and isinstance(maze, ModelAccess)
    assert env_capabilities(maze) == {"goals", "model", "reversible", "coverage"}
    assert env_capabilities(gymnasium.make(IDS[WallMaze])) == env_capabilities(maze)
    spec = maze.coverage_spec()
    assert isinstance(spec, CoverageSpec)
    assert spec.bounds == (-0.5, 9.5, -0.5, 9.5) and spec.cell == 0.5
    assert spec.free.shape == (20, 20) and spec.free.dtype == bool and spec.free.all()


def test_step_before_reset_raises() -> None:
    with pytest.raises(gymnasium.error.ResetNeeded):
        WallMaze().step(np.zeros(2, dtype=np.float32))


def test_render_and_plot(maze: WallMaze) -> None:
    env = WallMaze(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert maze.render() is None
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    assert maze.plot_layout(ax) is ax
    (walls,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(walls.get_segments()) == 121
    with pytest.raises(ValueError):
        WallMaze(render_mode="human")


# --------------------------------------------------------------------------- rewards


def test_reaching_the_goal() -> None:
    env = WallMaze()
    env.reset(seed=0)
    goal = np.array(env.config.goal)
    env.set_state(goal + np.array([-0.3, 0.0]))
    obs, reward, term, trunc, info = env.step(np.array([0.25, 0.0], dtype=np.float32))
    assert reward == 10.0 and term and not trunc and info["is_success"]
    env.set_state(goal + np.array([-0.3, 0.0]))
    obs, reward, term, trunc, info = env.step(np.array([0.1, 0.0], dtype=np.float32))
    assert reward == -1.0 and not term and not trunc and not info["is_success"]
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)


def test_truncation_at_max_steps() -> None:
    env = WallMaze(max_steps=5)
    env.reset(seed=0)
    for t in range(1, 6):
        _, reward, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
        assert reward == -1.0 and not term
        assert trunc == (t == 5)
    env.reset()
    _, _, _, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
    assert not trunc


def test_following_the_shortest_path_reaches_the_goal() -> None:
    """The maze is solvable within the time limit by walking the BFS cell path."""
    for cls in VARIANTS:
        env = cls()
        env.reset(seed=0)
        dist = env.cell_distances(env.goal_cell)
        for _ in range(env.config.max_steps):
            pos = env.get_state()
            cell = env.cell_of(pos)
            if cell == env.goal_cell:
                target = np.array(env.config.goal)
            else:
                target = np.array(min(env.neighbours(cell), key=lambda c: dist[c]), float)
            _, reward, term, _, _ = env.step((target - pos).astype(np.float32))
            if term:
                break
        assert term and reward == 10.0, cls


def test_compute_reward_vectorised(maze: WallMaze) -> None:
    rng = np.random.default_rng(0)
    goal = np.array(maze.config.goal, dtype=np.float32)
    ag = rng.uniform(-0.5, 9.5, (6, 5, 2)).astype(np.float32)
    ag[0, 0] = goal
    ag[1, 2] = goal + np.float32(0.1)  # distance 0.141 <= 0.15
    ag[2, 3] = goal + np.float32(0.11)  # distance 0.156 > 0.15
    dg = np.broadcast_to(goal, ag.shape)
    rewards = maze.compute_reward(ag, dg, None)
    success = maze.compute_terminated(ag, dg, None)
    assert rewards.shape == (6, 5) and rewards.dtype == np.float32
    assert success.shape == (6, 5) and success.dtype == bool
    assert success[0, 0] and success[1, 2] and not success[2, 3]
    assert np.array_equal(rewards, np.where(success, 10.0, -1.0).astype(np.float32))
    flat = maze.compute_reward(ag.reshape(-1, 2), dg.reshape(-1, 2), None)
    assert flat.shape == (30,) and np.array_equal(flat, rewards.reshape(-1))
    assert maze.compute_truncated(ag, dg, None).shape == (6, 5)
    assert not maze.compute_truncated(ag, dg, None).any()


# --------------------------------------------------------------------------- model access


def test_simulate_leaves_the_episode_alone() -> None:
    env = WallMaze()
    env.reset(seed=5)
    for _ in range(3):
        env.step(env.action_space.sample())
    state = env.get_state()
    rng_state = env.np_random.bit_generator.state
    steps = env._steps
    rng = np.random.default_rng(1)
    states = np.tile(state, (64, 1))
    for n in (1, 64):
        env.simulate(states[:n], rng.uniform(-1, 1, (n, 2)), rng)
    assert np.array_equal(env.get_state(), state)
    assert env.np_random.bit_generator.state == rng_state
    assert env._steps == steps
    assert np.array_equal(states, np.tile(state, (64, 1)))  # inputs untouched


def test_simulate_matches_step_exactly() -> None:
    for cls in VARIANTS:
        env = cls()
        env.reset(seed=11)
        rng = np.random.default_rng(2)
        contacts = 0
        for _ in range(300):
            action = (A * 1.05 * np.sign(rng.uniform(-1, 1, 2))).astype(np.float32)
            predicted, achieved = env.simulate(
                env.get_state()[None], action[None], copy_rng(env.np_random)
            )
            obs, _, term, trunc, info = env.step(action)
            contacts += info["wall_contacts"]
            assert np.array_equal(predicted[0], env.get_state())
            assert np.array_equal(achieved[0], env.get_state())
            assert np.array_equal(obs["achieved_goal"], predicted[0].astype(np.float32))
            if term or trunc:
                env.reset()
        assert contacts > 50


def test_get_and_set_state() -> None:
    env = WallMaze(max_steps=3)
    env.reset(seed=0)
    env.step(np.array([0.5, 0.5], dtype=np.float32))
    state = env.get_state()
    assert state.dtype == np.float64 and state.shape == (2,)
    state[0] = 5.0  # a copy
    assert env.get_state()[0] != 5.0
    target = np.array([4.2, 7.7])
    env.set_state(target)
    target[0] = 1.0
    assert np.array_equal(env.get_state(), [4.2, 7.7])
    _, _, _, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
    assert not trunc  # step 2 of 3: the counter was not reset by set_state
    _, _, _, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
    assert trunc
    for bad in ([0.5, 1.0], [-0.6, 1.0], [1.0, 9.5]):
        with pytest.raises(ValueError):
            env.set_state(np.array(bad))


def test_free_moves_reverse() -> None:
    """Assumption 1: a move without wall contact is undone by the opposite action."""
    env = WallMaze()
    rng = np.random.default_rng(4)
    states = rng.uniform(-0.4, 9.4, (2000, 2))
    states = np.rint(states) + np.clip(states - np.rint(states), -0.45, 0.45)
    actions = rng.uniform(-A, A, (2000, 2))
    nxt, _ = env.simulate(states, actions, rng)
    back, _ = env.simulate(nxt, -actions, rng)
    free = np.abs(nxt - (states + actions)).max(axis=1) < 1e-12
    assert free.sum() > 200
    assert np.allclose(back[free], states[free], atol=1e-9)


# --------------------------------------------------------------------------- determinism


def test_same_seed_same_trajectory() -> None:
    actions = np.random.default_rng(9).uniform(-1, 1, (200, 2)).astype(np.float32)

    def run(seed: int) -> np.ndarray:
        env = WallMaze(max_steps=1000)
        env.reset(seed=seed)
        return np.array([env.step(a)[0]["observation"] for a in actions])

    first = run(42)
    assert np.array_equal(first, run(42))
    assert not np.array_equal(first, run(43))  # the push-back noise follows the seed
