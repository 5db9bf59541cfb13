"""PID controllers and the LMDrive waypoint-to-control law (with LAD-Drive's re-tuned turn gains).

The controller is the one part of the closed loop that upstream tuned separately (Table 3, "controller
optimisation"), so every constant comes from ``conf/agent/*.yaml`` (``controller`` section) and the behaviour is
pinned by hand-computed tests. Waypoints are in the project ego frame (x forward, y left, metres); the output
follows CARLA's convention, where steer > 0 turns **right**.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lad_drive.errors import ConfigError


class PIDController:
    """K_P·e + K_I·mean(window) + K_D·(e_t − e_{t−1}).

    The window starts filled with zeros (as in LMDrive), so the integral term ramps up over the first
    ``window`` steps instead of jumping to the first error.
    """

    def __init__(self, k_p: float, k_i: float, k_d: float, window: int):
        if int(window) < 2:
            raise ConfigError(f"agent.controller PID window must be >= 2, got {window}")
        self.k_p, self.k_i, self.k_d = float(k_p), float(k_i), float(k_d)
        self.window_size = int(window)
        self.reset()

    def reset(self) -> None:
        self._errors: deque[float] = deque([0.0] * self.window_size, maxlen=self.window_size)

    def step(self, error: float) -> float:
        self._errors.append(float(error))
        integral = sum(self._errors) / len(self._errors)
        derivative = self._errors[-1] - self._errors[-2]
        return self.k_p * float(error) + self.k_i * integral + self.k_d * derivative

    @classmethod
    def from_config(cls, cfg: Mapping) -> PIDController:
        return cls(k_p=cfg["k_p"], k_i=cfg["k_i"], k_d=cfg["k_d"], window=cfg["window"])


@dataclass(frozen=True)
class ControlDecision:
    """The control of one tick plus the intermediate quantities (logged and plotted by the closed loop)."""

    steer: float
    throttle: float
    brake: float
    desired_speed: float
    aim: tuple[float, float]
    angle: float
    braking: bool


def path_curvature(waypoints: np.ndarray, min_chord_m: float = 0.5) -> float:
    """Largest Menger curvature 4·area / (|ab|·|bc|·|ca|) over consecutive triples of the path that starts at the
    car (the origin) and runs through ``waypoints`` [N, 2]; triples with a chord under ``min_chord_m`` (a car
    that plans to stop) are skipped, so near-coincident points do not read as a sharp turn."""
    pts = np.concatenate([np.zeros((1, 2)), np.asarray(waypoints, dtype=np.float64)])
    a, b, c = pts[:-2], pts[1:-1], pts[2:]
    ab, bc, ca = (np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1))
    ca = np.maximum(ca, 1e-9)  # a path that comes back to a point: the largest curvature, not a division by 0
    cross = np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    ok = np.minimum(ab, bc) >= min_chord_m
    if not ok.any():
        return 0.0
    return float(np.max(2.0 * cross[ok] / (ab[ok] * bc[ok] * ca[ok])))


class WaypointController:
    """LMDrive's ``control_pid`` on project-frame waypoints.

    1. desired speed = ‖wp_a − wp_b‖ / waypoint spacing (= 2·‖wp0 − wp1‖ at 0.5 s); optionally (not LMDrive's)
       capped at √(a_lat / κ), κ the planned path's largest curvature (``max_lateral_accel_mps2``);
    2. brake if desired speed < ``brake_speed`` or speed / desired speed > ``brake_ratio``;
    3. aim point = mean of the aim waypoints; heading error = atan2(−y_left, x_fwd) in units of 90°
       (positive = target to the right, the CARLA steer sign), zero while nearly stopped;
    4. steer = clip(turn PID(angle)); throttle = clip(speed PID(clip(v* − v, 0, clip_delta)), 0, max_throttle);
    5. post-processing: brake below ``brake_deadzone`` → 0, brake above ``brake_cuts_throttle`` → no throttle,
       steer × ``steer_scale``.

    Upstream computes the angle as deg(π/2 − atan2(fwd, right))/90, which equals the form above except for aim
    points behind and to the left of the car (upstream then steers right); we steer towards the target.
    """

    def __init__(self, cfg: Mapping):
        try:
            self.turn_pid = PIDController.from_config(cfg["turn_pid"])
            self.speed_pid = PIDController.from_config(cfg["speed_pid"])
            self.max_throttle = float(cfg["max_throttle"])
            self.clip_delta = float(cfg["clip_delta"])
            self.brake_speed = float(cfg["brake_speed"])
            self.brake_ratio = float(cfg["brake_ratio"])
            self.steer_scale = float(cfg["steer_scale"])
            self.brake_value = float(cfg["brake_value"])
            self.brake_deadzone = float(cfg["brake_deadzone"])
            self.brake_cuts_throttle = float(cfg["brake_cuts_throttle"])
            self.min_speed_for_steer = float(cfg["min_speed_for_steer"])
            self.waypoint_dt_s = float(cfg["waypoint_dt_s"])
            self.aim_waypoints = [int(i) for i in cfg["aim_waypoints"]]
            self.speed_waypoints = [int(i) for i in cfg["speed_waypoints"]]
            cap = cfg["max_lateral_accel_mps2"]
            self.max_lateral_accel = None if cap is None else float(cap)
        except KeyError as exc:
            raise ConfigError(f"agent.controller.{exc.args[0]} is missing (see conf/agent/default.yaml)") from None
        if len(self.speed_waypoints) != 2:
            raise ConfigError(f"agent.controller.speed_waypoints must name two waypoints, got {self.speed_waypoints}")
        if self.brake_speed <= 0:
            raise ConfigError(f"agent.controller.brake_speed must be > 0 (it guards v/v*), got {self.brake_speed}")
        if self.waypoint_dt_s <= 0:
            raise ConfigError(f"agent.controller.waypoint_dt_s must be > 0, got {self.waypoint_dt_s}")
        if self.max_lateral_accel is not None and self.max_lateral_accel <= 0:
            raise ConfigError(f"agent.controller.max_lateral_accel_mps2 must be > 0 or null, got {cap}")

    def reset(self) -> None:
        self.turn_pid.reset()
        self.speed_pid.reset()

    def desired_speed(self, waypoints: np.ndarray) -> float:
        a, b = self.speed_waypoints
        desired = float(np.linalg.norm(waypoints[a] - waypoints[b])) / self.waypoint_dt_s
        if self.max_lateral_accel is not None:
            kappa = path_curvature(waypoints)
            if kappa > 0.0:
                desired = min(desired, math.sqrt(self.max_lateral_accel / kappa))
        return desired

    def steering_angle(self, aim: np.ndarray, speed: float) -> float:
        """Heading error to the aim point in units of 90°, positive to the right (CARLA steer sign)."""
        if speed < self.min_speed_for_steer:
            return 0.0
        return math.degrees(math.atan2(-float(aim[1]), float(aim[0]))) / 90.0

    def step(self, waypoints: np.ndarray, speed: float) -> ControlDecision:
        """One control tick from the selected trajectory ``waypoints`` [5, 2] (ego frame) and the speed (m/s)."""
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2:
            raise ValueError(f"waypoints must be [N, 2] in the ego frame, got shape {wp.shape}")
        speed = float(speed)
        desired = self.desired_speed(wp)
        braking = desired < self.brake_speed or (speed / desired) > self.brake_ratio

        aim = wp[self.aim_waypoints].mean(axis=0)
        angle = self.steering_angle(aim, speed)
        steer = float(np.clip(self.turn_pid.step(angle), -1.0, 1.0))

        delta = float(np.clip(desired - speed, 0.0, self.clip_delta))
        throttle = float(np.clip(self.speed_pid.step(delta), 0.0, self.max_throttle))
        brake = self.brake_value if braking else 0.0
        if braking:
            throttle = 0.0
        if brake < self.brake_deadzone:
            brake = 0.0
        if brake > self.brake_cuts_throttle:
            throttle = 0.0
        return ControlDecision(
            steer=steer * self.steer_scale,
            throttle=throttle,
            brake=brake,
            desired_speed=desired,
            aim=(float(aim[0]), float(aim[1])),
            angle=angle,
            braking=braking,
        )
