"""The LMDrive control law with LAD-Drive's turn gains, pinned by hand-computed numbers.

Conventions: waypoints in the project ego frame (x forward, y left, 0.5 s apart); the output uses CARLA's sign
(steer > 0 turns right), so a target on the right (y < 0) must give a positive steer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lad_drive.agent.config import load_agent_config
from lad_drive.agent.pid import PIDController, WaypointController, path_curvature
from lad_drive.errors import ConfigError


@pytest.fixture
def controller_cfg():
    return load_agent_config().controller


def test_default_constants_match_the_paper_and_lmdrive(controller_cfg):
    assert dict(controller_cfg.turn_pid) == {"k_p": 1.2, "k_i": 0.8, "k_d": 0.35, "window": 40}
    assert dict(controller_cfg.speed_pid) == {"k_p": 5.0, "k_i": 0.5, "k_d": 1.0, "window": 40}
    assert (controller_cfg.max_throttle, controller_cfg.clip_delta) == (0.75, 0.35)
    assert (controller_cfg.brake_speed, controller_cfg.brake_ratio, controller_cfg.steer_scale) == (0.1, 1.1, 0.8)
    assert controller_cfg.initial_brake_ticks == 20
    assert controller_cfg.max_lateral_accel_mps2 is None  # LMDrive's law: no curvature speed cap by default


def test_pid_integral_is_the_mean_of_a_zero_filled_window():
    pid = PIDController(k_p=1.2, k_i=0.8, k_d=0.35, window=40)
    # e = 0.5: P 0.6, I 0.8 * 0.5/40, D 0.35 * (0.5 - 0).
    assert pid.step(0.5) == pytest.approx(0.6 + 0.8 * 0.5 / 40 + 0.35 * 0.5)
    # Same error again: the integral doubles, the derivative vanishes.
    assert pid.step(0.5) == pytest.approx(0.6 + 0.8 * 1.0 / 40)
    pid.reset()
    assert pid.step(0.0) == 0.0


def test_straight_waypoints_accelerate_without_steering(controller_cfg):
    control = WaypointController(controller_cfg)
    wp = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0]])
    decision = control.step(wp, speed=1.0)
    assert decision.desired_speed == pytest.approx(2.0)  # 2 * ||wp0 - wp1||
    assert decision.aim == (1.5, 0.0)
    assert decision.steer == 0.0 and decision.brake == 0.0
    # Speed PID on clip(2 - 1, 0, 0.35) = 0.35: 5*0.35 + 0.5*0.35/40 + 1.0*0.35 = 2.104 -> capped at 0.75.
    assert decision.throttle == pytest.approx(0.75)


def test_target_on_the_right_steers_right_with_the_carla_sign(controller_cfg):
    control = WaypointController(controller_cfg)
    wp = np.array([[1.0, -1.0], [2.0, -1.0], [3.0, -1.0], [4.0, -1.0], [5.0, -1.0]])
    decision = control.step(wp, speed=2.0)
    angle = math.degrees(math.atan2(1.0, 1.5)) / 90.0  # aim (1.5, -1): 33.7 deg to the right
    assert decision.angle == pytest.approx(angle)
    assert decision.steer == pytest.approx(0.8 * angle * (1.2 + 0.8 / 40 + 0.35))
    mirrored = WaypointController(controller_cfg).step(wp * np.array([1.0, -1.0]), speed=2.0)
    assert mirrored.steer == pytest.approx(-decision.steer)


def test_braking_rules(controller_cfg):
    stopped = np.zeros((5, 2))
    decision = WaypointController(controller_cfg).step(stopped, speed=3.0)
    assert decision.braking and decision.brake == 1.0 and decision.throttle == 0.0  # desired 0 < 0.1 m/s
    slow = np.array([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0], [2.0, 0.0], [2.5, 0.0]])  # desired 1 m/s
    assert WaypointController(controller_cfg).step(slow, speed=1.2).braking  # 1.2 / 1.0 > 1.1
    assert not WaypointController(controller_cfg).step(slow, speed=1.05).braking


def test_no_steering_while_stopped(controller_cfg):
    wp = np.array([[1.0, -3.0], [2.0, -3.0], [3.0, -3.0], [4.0, -3.0], [5.0, -3.0]])
    assert WaypointController(controller_cfg).step(wp, speed=0.0).steer == 0.0


def test_bad_controller_config_is_a_config_error(controller_cfg):
    broken = dict(controller_cfg)
    del broken["clip_delta"]
    with pytest.raises(ConfigError, match="agent.controller.clip_delta"):
        WaypointController(broken)
    with pytest.raises(ConfigError, match="window"):
        PIDController(1.0, 0.0, 0.0, window=1)


def test_partial_agent_configs_complete_from_the_defaults():
    from lad_drive.agent.config import as_agent_config

    # An experiment (Table 3 row 1) only states what it changes: LMDrive's original turn gains.
    cfg = as_agent_config({"agent": {"controller": {"turn_pid": {"k_p": 1.25, "k_i": 0.75, "k_d": 0.3}}}})
    assert dict(cfg.controller.turn_pid) == {"k_p": 1.25, "k_i": 0.75, "k_d": 0.3, "window": 40}
    assert cfg.buffer.max_frames is None and cfg.controller.steer_scale == 0.8  # null: the trained window
    with pytest.raises(ConfigError, match="unknown section"):
        as_agent_config({"controler": {}})


def _arc(radius_m: float, step_m: float, n: int = 5) -> np.ndarray:
    """Waypoints on a left-hand circle of ``radius_m`` through the origin, ``step_m`` of arc apart."""
    phi = np.arange(1, n + 1) * step_m / radius_m
    return np.stack([radius_m * np.sin(phi), radius_m * (1.0 - np.cos(phi))], -1)


def test_path_curvature_of_a_circle_is_one_over_its_radius():
    assert path_curvature(_arc(10.0, 2.0)) == pytest.approx(0.1, rel=1e-9)
    assert path_curvature(_arc(10.0, 2.0) * np.array([1.0, -1.0])) == pytest.approx(0.1, rel=1e-9)  # right turn
    assert path_curvature(np.stack([np.arange(1, 6) * 2.0, np.zeros(5)], -1)) == 0.0
    assert path_curvature(np.zeros((5, 2))) == 0.0  # a plan to stand still has no turn in it


def test_lateral_acceleration_cap_slows_into_sharp_turns_only(controller_cfg):
    """v* = 2·‖wp0 − wp1‖ = 8 m/s on a 10 m radius; a 2 m/s² cap allows √(2 · 10) ≈ 4.47 m/s there and leaves a
    straight plan (κ = 0) alone."""
    turn = _arc(10.0, 4.0)
    assert WaypointController(controller_cfg).desired_speed(turn) == pytest.approx(2 * np.linalg.norm(turn[0] - turn[1]))
    capped = WaypointController(dict(controller_cfg) | {"max_lateral_accel_mps2": 2.0})
    assert capped.desired_speed(turn) == pytest.approx(math.sqrt(20.0))
    straight = np.stack([np.arange(1, 6) * 4.0, np.zeros(5)], -1)
    assert capped.desired_speed(straight) == pytest.approx(8.0)
    assert capped.step(turn, speed=6.0).braking  # 6 / 4.47 > brake_ratio 1.1: the law brakes into the turn
    with pytest.raises(ConfigError, match="max_lateral_accel_mps2"):
        WaypointController(dict(controller_cfg) | {"max_lateral_accel_mps2": 0.0})
