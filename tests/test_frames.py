"""Coordinate conventions (docs/coordinates.md): hand-computed cases for every conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lad_drive.data import frames


def test_gps_to_ego_facing_north():
    # Compass 0 = north. A point 10 m north is 10 m ahead; a point 3 m west (gps_y = -3) is 3 m to the left.
    origin = np.array([100.0, 50.0])
    pts = np.array([[110.0, 50.0], [100.0, 47.0]])
    ego = frames.gps_to_ego(pts, origin, theta=0.0)
    np.testing.assert_allclose(ego, [[10.0, 0.0], [0.0, 3.0]], atol=1e-12)


def test_gps_to_ego_facing_east():
    # Facing east (θ = π/2): east is forward, north is left.
    ego = frames.gps_to_ego(np.array([[0.0, 5.0], [2.0, 0.0]]), np.zeros(2), theta=math.pi / 2)
    np.testing.assert_allclose(ego, [[5.0, 0.0], [0.0, 2.0]], atol=1e-12)


def test_gps_ego_roundtrip():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(20, 2)) * 30
    origin = rng.normal(size=2)
    theta = 1.234
    back = frames.ego_to_gps(frames.gps_to_ego(pts, origin, theta), origin, theta)
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_matches_upstream_lmdrive_frame_then_conversion():
    # Upstream: local = R(pi/2 + θ)^T (p - p_t)  -> forward = -y, right = +x.  Then x_fwd = -y_l, y_left = -x_l.
    rng = np.random.default_rng(1)
    d = rng.normal(size=(7, 2)) * 10
    theta = -2.1
    a = math.pi / 2 + theta
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    local_lmdrive = d @ rot  # row vectors: (R^T d^T)^T = d R
    ours = frames.gps_to_ego(d, np.zeros(2), theta)
    np.testing.assert_allclose(frames.lmdrive_ego_to_ego(local_lmdrive), ours, atol=1e-9)


def test_carla_world_and_compass():
    # CARLA yaw 0 faces +x_world = east -> compass π/2; moving along +x_world is moving east (gps_y grows).
    assert frames.carla_yaw_to_compass(0.0) == pytest.approx(math.pi / 2)
    gx, gy = frames.carla_world_to_gps(10.0, 0.0)
    assert (gx, gy) == (pytest.approx(0.0), pytest.approx(10.0))
    # A car at the origin with CARLA yaw 0 sees a point at x_world = 10 straight ahead.
    theta = frames.carla_yaw_to_compass(0.0)
    np.testing.assert_allclose(frames.gps_to_ego(np.array([gx, gy]), np.zeros(2), theta), [10.0, 0.0], atol=1e-12)
    # ... and a point at y_world = +5 (to the right in CARLA's left-handed frame) at y_left = -5.
    gx, gy = frames.carla_world_to_gps(0.0, 5.0)
    np.testing.assert_allclose(frames.gps_to_ego(np.array([gx, gy]), np.zeros(2), theta), [0.0, -5.0], atol=1e-12)


def test_relative_yaw_left_turn_positive():
    # Turning left = compass decreasing (compass is clockwise).
    assert frames.relative_yaw(theta=-0.3, theta_ref=0.0) == pytest.approx(0.3)
    assert frames.relative_yaw(theta=math.pi - 0.1, theta_ref=-math.pi + 0.1) == pytest.approx(0.2)


def test_lidar_frames():
    # Raw sensor (yaw -90): x_s = left, y_s = forward.  A point 10 m ahead, 2 m left:
    raw = np.array([[2.0, 10.0, -2.5, 0.7]], dtype=np.float32)
    ego = frames.lmdrive_lidar_to_ego(raw)
    np.testing.assert_allclose(ego, [[10.0, 2.0, -2.5, 0.7]])
    np.testing.assert_allclose(frames.ego_to_lmdrive_lidar(ego), raw)
    # LMDrive's rotate_lidar(-90): p @ [[0,-1],[1,0]] = (y_s, -x_s) = (forward, right).
    rotated = raw[:, :2] @ np.array([[0.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(frames.ego_lidar_to_memfuser(ego)[:, :2], rotated)


def test_wrap_angle():
    np.testing.assert_allclose(frames.wrap_angle(np.array([3 * math.pi, -math.pi, math.pi])), [math.pi] * 3)
