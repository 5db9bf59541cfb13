"""The LiDAR kerb guard (``agent.kerb_guard``, lad_drive/agent/kerb_guard.py; off by default).

Contract: the model's chosen mode is driven unless at least ``min_points`` wall returns (between ``min_height_m``
and ``max_height_m`` above the ground, in cells whose tallest return stays below ``tall_height_m``) lie within
``half_width_m`` of its path car → waypoints; then the highest-scoring mode with a clear corridor and at least
``min_relative_score`` of the chosen one's score is driven, and with none the choice stands. Vehicles, walls behind
the car and walls beyond a plan's end never make it switch."""

from __future__ import annotations

import numpy as np
import pytest

from lad_drive.agent.kerb_guard import KerbGuard
from lad_drive.errors import ConfigError

ON = KerbGuard(enabled=True)
XS = np.linspace(2.0, 10.0, 5)
STRAIGHT = np.stack([XS, np.zeros(5)], -1)
EARLY_LEFT = np.stack([XS, 0.08 * XS**2], -1)  # bends left at once: 8 m left of the lane 10 m ahead


def returns(xy: np.ndarray, heights: np.ndarray | float) -> np.ndarray:
    """LiDAR returns at vehicle-frame points ``xy`` [N, 2] and ``heights`` above the ground, as the sensor (1.3 m
    ahead, 2.5 m up) reports them."""
    cloud = np.zeros((len(xy), 4), np.float32)
    cloud[:, :2] = xy - [ON.sensor_x_m, 0.0]
    cloud[:, 2] = np.broadcast_to(heights, len(xy)) - ON.sensor_height_m
    return cloud


def wall(y: float, x0: float = 0.0, x1: float = 20.0, height: float = 0.6) -> np.ndarray:
    """A road-edge wall along x at lateral offset ``y``: returns every 0.2 m at ``height``."""
    xs = np.arange(x0, x1, 0.2)
    return returns(np.stack([xs, np.full_like(xs, y)], -1), height)


def test_a_plan_into_the_kerb_is_blocked_and_one_along_the_lane_is_not():
    walls = ON.wall_points(wall(2.5))  # the left kerb of a 3.5 m lane, 2.5 m from its centre
    assert not ON.blocked(walls, STRAIGHT)
    assert ON.blocked(walls, EARLY_LEFT)


def test_the_guard_drives_the_best_clear_mode_and_keeps_a_clear_choice():
    modes = np.stack([EARLY_LEFT, STRAIGHT, STRAIGHT + [0.0, -0.5]])
    scores = np.array([0.6, 0.1, 0.3])
    cloud = wall(2.5)
    assert ON.choose(cloud, modes, scores, chosen=0) == 2, "the highest-scoring clear mode, not the first clear one"
    assert ON.choose(cloud, modes, scores, chosen=1) == 1, "a clear choice stands"
    assert KerbGuard().choose(cloud, modes, scores, chosen=0) == 0, "off by default"
    assert ON.choose(None, modes, scores, chosen=0) == 0, "no cloud, no change"


def test_a_choice_stands_when_every_mode_is_blocked_or_too_unlikely():
    modes = np.stack([EARLY_LEFT, STRAIGHT])
    cloud = wall(2.5)
    assert ON.choose(cloud, modes, np.array([0.99, 0.01]), chosen=0) == 0, "0.01 < 0.05 x 0.99"
    assert ON.choose(cloud, modes, np.array([0.9, 0.1]), chosen=0) == 1
    blocked_ahead = np.concatenate([cloud, wall(-0.5, 3.0, 4.0)])  # a wall right across the lane ahead
    assert ON.choose(blocked_ahead, modes, np.array([0.9, 0.1]), chosen=0) == 0


def test_vehicles_walls_behind_and_walls_beyond_the_plan_do_not_count():
    xs = np.arange(4.0, 8.0, 0.2)
    car = np.concatenate([returns(np.stack([xs, np.full_like(xs, 0.5)], -1), h) for h in (0.5, 1.0, 1.5)])
    assert len(ON.wall_points(car)) == 0, "a cell with a 1.5 m return is a vehicle's"
    assert not ON.blocked(ON.wall_points(wall(0.5, -6.0, -1.0)), STRAIGHT), "behind the car"
    assert not ON.blocked(ON.wall_points(wall(0.0, 12.0, 14.0)), STRAIGHT), "beyond the plan's 10 m"
    ground = returns(np.stack([XS, np.zeros(5)], -1), 0.05)
    assert len(ON.wall_points(ground)) == 0, "the road's own returns"


def test_its_config_is_checked():
    assert KerbGuard.from_config({"enabled": True, "half_width_m": 1.2}).half_width_m == 1.2
    assert KerbGuard.from_config(None) == KerbGuard()
    with pytest.raises(ConfigError, match="Key 'enable' not in 'KerbGuard'"):
        KerbGuard.from_config({"enable": True})
    with pytest.raises(ConfigError, match="tall_height_m"):
        KerbGuard.from_config({"max_height_m": 1.5})
    from lad_drive.agent.config import as_agent_config

    assert as_agent_config(None).kerb_guard.enabled is False
    assert as_agent_config({"kerb_guard": {"enabled": True}}).kerb_guard.enabled is True
