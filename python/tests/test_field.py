"""The field at 10^5 points in one call matches the scalar path (one point per call) bit for
bit, and the speed of both is printed."""

import time

import numpy as np
import pytest

import igc
from conftest import SCENARIOS

N = 100_000


@pytest.mark.parametrize("name", ["paper-simulink", "paper-obstacles"])
def test_field_at_1e5_points_matches_scalar_path(name):
    sc = igc.Scenario(SCENARIOS / f"{name}.toml")
    rng = np.random.default_rng(7)
    points = rng.uniform(-15.0, 15.0, (N, 3))
    t = 3.0
    started = time.perf_counter()
    many = sc.field(points, t)
    vector_s = time.perf_counter() - started

    started = time.perf_counter()
    one = [sc.field_at(p, t) for p in points.tolist()]
    loop_s = time.perf_counter() - started

    assert many["F"].shape == (N, 3) and many["mode"].dtype == np.uint8
    for key in ("F", "dist", "r_star", "s_star", "mode", "obs_dist"):
        scalar = np.array([o[key] for o in one])
        assert np.array_equal(
            np.asarray(many[key], dtype=np.float64).view(np.uint64),
            np.asarray(scalar, dtype=np.float64).view(np.uint64),
        ), f"{key} differs"
    ratio = loop_s / vector_s
    print(
        f"\n{name}: field at {N} points: one call {vector_s:.3f} s "
        f"({1e6 * vector_s / N:.2f} us/point), a Python loop of field_at {loop_s:.3f} s "
        f"({1e6 * loop_s / N:.2f} us/point): {ratio:.1f}x"
    )
    # The figure is the benchmark (33-50x on the quiet two-core VM); the floor is what holds
    # on a loaded one, where the call gets one core of its two. The Rust evaluation (the
    # global closest-point search's sampling) is most of a single call's cost.
    assert ratio >= 5.0


def test_time_per_point_and_checks():
    sc = igc.Scenario(SCENARIOS / "paper-simulink.toml")
    points = np.array([[20.0, -10.0, 5.0], [0.0, 10.0, 0.0]])
    times = np.array([0.0, 5.0])
    out = sc.field(points, times)
    for k in range(2):
        one = sc.field_at(points[k].tolist(), float(times[k]))
        assert np.array_equal(out["F"][k], one["F"])
    c = sc.closest(points, times)
    assert np.array_equal(c["s"], out["s_star"]) and np.array_equal(c["r"], out["r_star"])
    assert np.allclose(c["dist"], out["dist"], rtol=1e-12, atol=1e-12)
    o = sc.obstacles(points, 0.0)
    assert np.all(np.isinf(o["distance"])) and np.all(o["index"] == -1)
    with pytest.raises(ValueError, match="point 1"):
        sc.field(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]), 0.0)
    with pytest.raises(ValueError, match="shape"):
        sc.field(np.zeros((4, 2)), 0.0)
    with pytest.raises(ValueError, match="2 times for 3 points"):
        sc.field(np.zeros((3, 3)), np.zeros(2))


def test_obstacle_distances():
    sc = igc.Scenario(SCENARIOS / "paper-obstacles.toml")
    far = np.array([[1e3, 1e3, 1e3]])
    o = sc.obstacles(far, 0.0)
    assert o["index"][0] >= 0 and o["distance"][0] > 100.0 and not o["inside"][0]
    f = sc.field(far, 0.0)
    assert f["obs_dist"][0] == o["distance"][0]
