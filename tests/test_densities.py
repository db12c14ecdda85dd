"""Density estimators: grid and SimHash counts against hand values and a naive dictionary."""

from __future__ import annotations

import math
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etgl_cli import registry
from etgl_cli.errors import UserError
from etgl_cli.seeding import component_rng
from etgl_plugins.densities import validate_density_spec
from etgl_plugins.densities.grid import GridConfig, GridDensity
from etgl_plugins.densities.simhash import SimHashConfig, SimHashDensity


def ctx(goal_dim=2, seed=0, coverage=None):
    return SimpleNamespace(
        goal_dim=goal_dim, rng=lambda name: component_rng(seed, name), coverage=coverage
    )


def grid(cell=0.5, **kw):
    return GridDensity(GridConfig(cell=cell, **kw), ctx())


# --------------------------------------------------------------------------- grid


def test_grid_counts_by_hand():
    d = grid(0.5)
    # (0.1, 0.1) and (0.4, 0.49) share cell (0, 0); (-0.1, -0.1) is cell (-1, -1).
    d.increment(np.array([[0.1, 0.1], [0.4, 0.49], [-0.1, -0.1]], np.float32))
    assert d.value(np.array([[0.2, 0.2]]))[0] == 2.0
    assert d.value(np.array([[-0.3, -0.01]]))[0] == 1.0
    assert d.value(np.array([[0.5, 0.1]]))[0] == 0.0  # x = 0.5 starts cell (1, 0)
    assert d.value(np.array([[100.0, -50.0]]))[0] == 0.0  # far outside the table
    assert d.visited() == 2


def test_grid_repeats_in_one_increment_add_up_and_amount_scales():
    d = grid(1.0)
    d.increment(np.array([[0.5, 0.5]] * 3), amount=0.25)
    d.increment(np.array([[0.9, 0.1]]), amount=0.25)  # single-point fast path
    assert d.value(np.array([[0.0, 0.0]]))[0] == pytest.approx(1.0)
    assert d.value_one(np.array([0.2, 0.7], np.float32)) == pytest.approx(1.0)


def test_grid_value_keeps_leading_shape():
    d = grid(0.5)
    d.increment(np.array([[1.2, 3.4]]))
    pts = np.zeros((4, 3, 2))
    pts[2, 1] = (1.1, 3.1)
    out = d.value(pts)
    assert out.shape == (4, 3)
    assert out[2, 1] == 1.0 and out.sum() == 1.0


def test_grid_growth_keeps_earlier_counts():
    d = grid(0.5)
    d.increment(np.array([[0.1, 0.1]]))
    d.increment(np.array([[30.0, -20.0]]))
    d.increment(np.array([[-40.0, 40.0], [0.2, 0.2]]))
    assert d.value(np.array([[0.3, 0.3], [30.2, -19.9], [-39.9, 40.1]])).tolist() == [
        2.0,
        1.0,
        1.0,
    ]


def test_grid_refuses_a_table_past_max_cells():
    d = grid(0.5, max_cells=1000)
    d.increment(np.array([[0.0, 0.0]]))
    with pytest.raises(UserError, match="simhash"):
        d.increment(np.array([[1000.0, 1000.0]]))


def test_grid_origin_shifts_the_cells_by_hand():
    # The authors' Wall-maze grid: side 1 from -0.5, so cell (0, 0) is [-0.5, 0.5)^2, the
    # maze cell around (0, 0), and x = 0.5 (a wall line) starts cell (1, 0).
    d = grid(1.0, origin=-0.5)
    d.increment(np.array([[0.4, 0.4], [-0.4, 0.3], [0.5, 0.0]]))
    assert d.value(np.array([[0.0, 0.0], [0.6, -0.2], [-0.6, 0.0]])).tolist() == [2.0, 1.0, 0.0]
    lookup = d.scalar_lookup()
    assert [lookup(np.array([[x, 0.1]])) for x in (-0.49, 0.49, 0.5, 1.49)] == [2, 2, 1, 1]
    plain = grid(1.0)  # from 0: (0.4, 0.4) and (-0.4, 0.3) are in different cells
    plain.increment(np.array([[0.4, 0.4], [-0.4, 0.3]]))
    assert plain.value(np.array([[0.0, 0.0]]))[0] == 1.0
    per_axis = grid(1.0, origin=[-0.5, 0.25])
    per_axis.increment(np.array([[0.4, 0.3], [0.4, 1.2]]))  # y cells [0.25, 1.25): one
    assert per_axis.value_one(np.array([-0.2, 0.9])) == 2.0
    with pytest.raises(UserError, match="origin"):
        grid(1.0, origin=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="origin"):
        grid(1.0, origin=[float("nan"), 0.0])


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=1, max_size=40),
    st.sampled_from([0.25, 0.5, 1.0]),
    st.sampled_from([0.0, -0.5, 0.3]),
)
def test_grid_matches_a_naive_dictionary(points, cell, origin):
    d = grid(cell, origin=origin)
    naive: Counter = Counter()

    def key(x: float, y: float) -> tuple[int, int]:
        return math.floor((x - origin) / cell), math.floor((y - origin) / cell)

    for i, p in enumerate(points):
        if i % 2:
            d.increment(np.array([p]))
        else:
            d.increment(np.array([p, p]))
            naive[key(*p)] += 1
        naive[key(*p)] += 1
    probe = np.array([*points, (25.0, 25.0)])
    expected = [naive[key(x, y)] for x, y in probe]
    assert d.value(probe).tolist() == expected
    assert [d.value_one(p) for p in probe] == expected
    lookup = d.scalar_lookup()
    assert [lookup(p[None]) for p in probe] == expected


def test_grid_state_round_trip():
    d = grid(0.5)
    d.increment(np.array([[1.0, 2.0], [3.0, -4.0]]))
    e = grid(0.5)
    e.load_state_dict(d.state_dict())
    d.increment(np.array([[1.0, 2.0]]))
    e.increment(np.array([[1.0, 2.0]]))
    probe = np.array([[1.1, 2.1], [3.2, -3.9], [9.0, 9.0]])
    assert d.value(probe).tolist() == e.value(probe).tolist() == [2.0, 1.0, 0.0]


# --------------------------------------------------------------------------- simhash


def test_simhash_codes_by_hand():
    d = SimHashDensity(SimHashConfig(bits=2, center=[0.0, 0.0]), ctx())
    d.projection = np.array([[1.0, 0.0], [0.0, 1.0]])  # bit 0: x >= 0, bit 1: y >= 0
    pts = np.array([[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [0.0, -2.0]])
    assert d.codes(pts).tolist() == [3, 2, 1, 0, 1]
    d.increment(pts[[0, 0, 2, 4]])
    assert d.value(np.array([[5.0, 5.0], [3.0, -3.0], [-3.0, -3.0]])).tolist() == [2.0, 2.0, 0.0]


def test_simhash_projection_comes_from_its_own_stream():
    a = SimHashDensity(SimHashConfig(bits=8), ctx(seed=3))
    b = SimHashDensity(SimHashConfig(bits=8), ctx(seed=3))
    c = SimHashDensity(SimHashConfig(bits=8), ctx(seed=4))
    assert np.array_equal(a.projection, b.projection)
    assert not np.array_equal(a.projection, c.projection)
    assert np.array_equal(a.projection, component_rng(3, "density").standard_normal((8, 2)))


def test_simhash_centre_defaults_to_the_coverage_box():
    cov = SimpleNamespace(bounds=(-0.5, 9.5, -0.5, 9.5))
    d = SimHashDensity(SimHashConfig(), ctx(coverage=cov))
    assert d.center.tolist() == [4.5, 4.5]
    with pytest.raises(UserError, match="one per dimension"):
        SimHashDensity(SimHashConfig(center=[1.0]), ctx())


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=30))
def test_simhash_matches_a_naive_dictionary(points):
    d = SimHashDensity(SimHashConfig(bits=6), ctx(seed=1))
    naive: Counter = Counter()
    for p in points:
        d.increment(np.array([p]))
        bits = (np.array(p) - d.center) @ d.projection.T >= 0
        naive[tuple(bits.tolist())] += 1
    for p in points:
        bits = (np.array(p) - d.center) @ d.projection.T >= 0
        assert d.value(np.array([p]))[0] == naive[tuple(bits.tolist())]
    e = SimHashDensity(SimHashConfig(bits=6), ctx(seed=99))
    e.load_state_dict(d.state_dict())
    assert np.array_equal(e.value(np.array(points)), d.value(np.array(points)))


# --------------------------------------------------------------------------- specs


def test_density_specs_are_validated_through_the_registry():
    assert set(registry.names("densities")) >= {"grid", "simhash"}
    assert validate_density_spec({"name": "grid"})["cell"] == 0.5
    with pytest.raises(UserError, match="Registered density estimators: grid"):
        validate_density_spec({"name": "grd"})
    with pytest.raises(ValueError, match="cell"):
        validate_density_spec({"name": "grid", "cell": -1})
    with pytest.raises(ValueError, match="name"):
        validate_density_spec({"cell": 0.5})
    for name in registry.names("densities"):
        entry = registry.get("densities", name)
        entry.config_model()  # every default config validates
        assert entry.description
