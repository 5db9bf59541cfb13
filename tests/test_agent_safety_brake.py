"""The LiDAR safety brake (``agent.safety_brake``, lad_drive/agent/safety_brake.py; off by default).

Contract: the agent brakes, without steering differently, when at least ``min_points`` returns standing between
``min_height_m`` and ``max_height_m`` above the ground lie within ``half_width_m`` of the selected trajectory's path
(extended straight on) and closer along it than ``min_distance_m + headway_s * speed``. Kerb-high walls beside the
path, cars in the next lane and cars round a bend the car is not taking do not stop it."""

from __future__ import annotations

import numpy as np
import pytest

from lad_drive.agent.safety_brake import SafetyBrake
from lad_drive.errors import ConfigError

ON = SafetyBrake.from_config({"enabled": True})  # conf/agent/default.yaml's corridor, switched on
STRAIGHT = np.stack([np.linspace(2.0, 10.0, 5), np.zeros(5)], -1)


def car_at(x: float, y: float, height: float = 1.5, points: int = 5) -> np.ndarray:
    """Returns of a car's flank at (x, y) in the vehicle frame, as the LiDAR (1.3 m ahead, 2.5 m up) reports them."""
    cloud = np.zeros((points, 4), np.float32)
    cloud[:, 0] = x - ON.sensor_x_m
    cloud[:, 1] = y + np.linspace(-0.5, 0.5, points)
    cloud[:, 2] = height - ON.sensor_height_m
    return cloud


def test_a_car_in_the_path_within_the_braking_distance_stops_the_car():
    assert ON.obstacle_ahead(car_at(3.5, 0.0), STRAIGHT, speed=0.0)
    assert not SafetyBrake.from_config(None).obstacle_ahead(car_at(3.5, 0.0), STRAIGHT, speed=0.0), "off by default"
    assert not ON.obstacle_ahead(car_at(6.0, 0.0), STRAIGHT, speed=0.0), "beyond 4 m when standing"
    assert not ON.obstacle_ahead(car_at(3.5, 3.5), STRAIGHT, speed=0.0), "a car in the next lane"
    assert not ON.obstacle_ahead(car_at(3.5, 0.0, height=0.9), STRAIGHT, speed=0.0), "a kerb-high wall"
    assert not ON.obstacle_ahead(car_at(3.5, 0.0, points=2), STRAIGHT, speed=0.0), "fewer than min_points"
    assert not ON.obstacle_ahead(car_at(15.0, 0.0), STRAIGHT, speed=2.0), "beyond 4 m + 1 s x 2 m/s"
    assert ON.obstacle_ahead(car_at(15.0, 0.0), STRAIGHT, speed=12.0), "within 4 m + 1 s x 12 m/s"
    assert ON.obstacle_ahead(car_at(15.0, 0.0), STRAIGHT[:2] * 0.2, speed=12.0), "the path extended straight on"
    assert not ON.obstacle_ahead(None, STRAIGHT, speed=0.0) and not ON.obstacle_ahead(np.zeros((0, 4)), STRAIGHT, 0.0)


def test_the_corridor_follows_the_trajectory_round_a_bend():
    angle = np.linspace(0.0, np.pi / 2, 6)[1:]
    left_turn = np.stack([8.0 * np.sin(angle), 8.0 * (1 - np.cos(angle))], -1)  # a quarter circle of 8 m radius
    assert not ON.obstacle_ahead(car_at(9.0, -0.5), left_turn, speed=8.0), "straight on, where the car is not going"
    assert ON.obstacle_ahead(car_at(5.7, 2.3), left_turn, speed=8.0), "on the bend it takes"


def test_its_config_is_checked():
    assert SafetyBrake.from_config({"enabled": True, "half_width_m": 1.0}).half_width_m == 1.0
    with pytest.raises(ConfigError, match="agent.safety_brake config: Key 'enable' not in"):
        SafetyBrake.from_config({"enable": True})
    with pytest.raises(ConfigError, match="min_height_m"):
        SafetyBrake.from_config({"min_height_m": 3.0})
    from lad_drive.agent.config import as_agent_config

    assert as_agent_config(None).safety_brake.enabled is False
    assert as_agent_config({"safety_brake": {"enabled": True}}).safety_brake.enabled is True


def test_the_kerb_corridor_sees_the_road_edge_walls_the_brake_ignores():
    """``agent.kerb_avoidance`` is the same corridor test in the band below the brake's: a 1 m wall's returns."""
    kerb = SafetyBrake.from_config({"enabled": True}, "kerb_avoidance")
    assert kerb.max_height_m <= ON.min_height_m
    assert kerb.obstacle_ahead(car_at(3.5, 0.0, height=0.8), STRAIGHT, speed=0.0), "a wall across the path"
    assert not ON.obstacle_ahead(car_at(3.5, 0.0, height=0.8), STRAIGHT, speed=0.0)
    assert not kerb.obstacle_ahead(car_at(3.5, 0.0, height=0.05), STRAIGHT, speed=0.0), "the ground"
    assert not kerb.obstacle_ahead(car_at(3.5, 1.75 + 0.5, height=0.8), STRAIGHT, speed=0.0), "the lane's own kerb"
