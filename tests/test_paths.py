"""Planned slave paths: every kind moves at its configured speed."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.config import LawnmowerPath, SinusoidPath, SlaveConfig, StraightPath, WaypointsPath
from agents.models.paths import build_trajectory, lawnmower_waypoints_m

coord = st.floats(-1000.0, 1000.0, allow_nan=False)
speed = st.floats(0.5, 5.0)
heading = st.floats(-360.0, 360.0)
paths = st.one_of(
    st.just(StraightPath()),
    st.builds(SinusoidPath, amplitude_deg=st.floats(0.0, 90.0), period_s=st.floats(20.0, 500.0)),
    st.builds(
        LawnmowerPath,
        leg_m=st.floats(20.0, 500.0),
        spacing_m=st.floats(10.0, 200.0),
        turn=st.sampled_from(["left", "right"]),
    ),
    st.builds(WaypointsPath, points=st.lists(st.tuples(coord, coord), min_size=1, max_size=5)),
)


@settings(max_examples=60, deadline=None)
@given(coord, coord, heading, speed, paths)
def test_path_speed_equals_configured_speed(x: float, y: float, h: float, v: float, path: object) -> None:
    slave = SlaveConfig(name="s", start=(x, y), heading_deg=h, speed=v, path=path)  # type: ignore[arg-type]
    traj = build_trajectory(slave, 300.0)
    steps = np.diff(traj.positions_m, axis=0)
    assert np.allclose(np.hypot(steps[:, 0], steps[:, 1]), v)
    assert np.allclose(traj.positions_m[0], (x, y))


def test_sinusoid_heading_follows_the_reading() -> None:
    slave = SlaveConfig(name="s", start=(0.0, 0.0), heading_deg=45.0, speed=3.0, path=SinusoidPath())
    traj = build_trajectory(slave, 1000.0)
    t_mid = 62.5  # a quarter period: the heading swing peaks
    assert math.isclose(
        traj.heading_at(62.0), math.radians(45.0 + 30.0 * math.sin(2 * math.pi * t_mid / 250.0))
    )
    assert len(traj.times_s) == 1001


def test_waypoints_are_reached_in_order() -> None:
    pts = [(100.0, 0.0), (100.0, 100.0)]
    slave = SlaveConfig(name="s", start=(0.0, 0.0), speed=2.0, path=WaypointsPath(points=pts))
    traj = build_trajectory(slave, 200.0)
    d0 = np.hypot(*(traj.positions_m - pts[0]).T)
    d1 = np.hypot(*(traj.positions_m - pts[1]).T)
    assert d0.min() <= 2.0 and d1.min() <= 2.0
    assert np.argmin(d0) < np.argmin(d1)


def test_lawnmower_corners_alternate() -> None:
    slave = SlaveConfig(
        name="s", start=(0.0, 0.0), heading_deg=0.0, path=LawnmowerPath(leg_m=100.0, spacing_m=20.0)
    )
    corners = lawnmower_waypoints_m(slave, slave.path, 500.0)  # type: ignore[arg-type]
    assert np.allclose(corners[:4], [(100.0, 0.0), (100.0, 20.0), (0.0, 20.0), (0.0, 40.0)])


def test_nodes_sample_the_path_at_dt() -> None:
    slave = SlaveConfig(name="s", start=(0.0, 0.0), heading_deg=90.0, speed=3.0)
    nodes = build_trajectory(slave, 100.0).nodes_m(10, 10.0)
    assert nodes.shape == (11, 2)
    assert np.allclose(nodes[:, 1], np.arange(11) * 30.0)


def test_a_planned_path_is_integrated_once_shared_read_only_and_sampled_once() -> None:
    """planned_trajectory: the build_trajectory of the config, the same object for an equal config, its
    arrays and node rows read-only; sample_nodes of one path is computed once per (steps, dt)."""
    from agents.cores.factory import planned_trajectory

    slave = SlaveConfig(name="s", start=(3.0, -4.0), heading_deg=30.0, speed=1.5,
                        path=SinusoidPath(amplitude_deg=20.0, period_s=300.0))  # fmt: skip
    fresh = build_trajectory(slave, 600.0)
    shared = planned_trajectory(slave, 600.0)
    assert planned_trajectory(SlaveConfig(**{f: getattr(slave, f) for f in slave.__struct_fields__}), 600.0) is shared
    assert planned_trajectory(slave, 300.0) is not shared
    assert np.array_equal(shared.positions_m, fresh.positions_m) and not shared.positions_m.flags.writeable
    nodes = shared.sample_nodes(20, 30.0)
    assert shared.sample_nodes(20, 30.0) is nodes and shared.sample_nodes(10, 30.0) is not nodes
    assert np.array_equal(nodes.positions_m, fresh.sample_nodes(20, 30.0).positions_m)
    assert not nodes.positions_m.flags.writeable
