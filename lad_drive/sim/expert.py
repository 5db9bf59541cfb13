"""The privileged expert: pure pursuit on the instructed route, a speed PID, car following and yielding.

It sees the world state (route, other vehicles' positions and velocities), like LMDrive's AutoPilot, and outputs
CARLA-style controls that go through exactly the same control map as an agent's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from lad_drive.sim.scene import RoutePath
from lad_drive.sim.types import Control, clamp


@dataclass
class ExpertState:
    target_speed: float
    should_slow: bool
    should_brake: bool
    lead_id: int | None
    hazard_ids: list[int]


class SpeedPID:
    def __init__(self, kp: float, ki: float, kd: float, window: int):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.errors: deque[float] = deque([0.0] * window, maxlen=window)

    def step(self, error: float) -> float:
        self.errors.append(error)
        integral = float(np.mean(self.errors))
        derivative = self.errors[-1] - self.errors[-2]
        return self.kp * error + self.ki * integral + self.kd * derivative


class Expert:
    def __init__(self, expert_cfg, ego_cfg, route: RoutePath, dt: float):
        self.cfg = expert_cfg
        self.route = route
        self.dt = dt
        self.wheelbase = float(ego_cfg.length_m)  # highway-env's bicycle: CoG at mid-length, lf = lr = L/2
        self.max_steer = math.radians(float(ego_cfg.max_steer_angle_deg))
        pid = expert_cfg.speed_pid
        self.pid = SpeedPID(float(pid.kp), float(pid.ki), float(pid.kd), int(pid.window))
        self.state = ExpertState(float(expert_cfg.target_speed_mps), False, False, None, [])

    def act(self, position: np.ndarray, heading: float, speed: float, progress: float, others: list,
            light_ahead: tuple[int, float, int] | None = None) -> Control:
        """``others``: vehicles with ``position``, ``velocity``, ``actor_id``; ``progress``: route arc length;
        ``light_ahead``: (light id, stop-line arc length, state 0 red / 1 yellow / 2 green) of the next light."""
        cfg = self.cfg
        steer = self._steer(position, heading, speed, progress)
        desired = float(cfg.target_speed_mps)
        # Slow for junctions and roundabouts within braking distance ahead.
        look = progress + speed * speed / (2.0 * float(cfg.junction_slow_decel_mps2)) + float(cfg.junction_slow_margin_m)
        lo, hi = self.route.at(progress), self.route.at(look)
        should_slow = bool(self.route.junction[lo:hi + 1].any())
        if should_slow:
            desired = min(desired, float(cfg.turn_speed_mps))
        lead_id, lead_speed_limit = self._lead(position, heading, speed, progress, others)
        desired = min(desired, lead_speed_limit)
        desired = min(desired, self._light_speed(speed, progress, light_ahead))
        # Yield before entering a junction; once inside, only to vehicles ahead (waiting for the ones behind
        # would deadlock a roundabout: they wait for us).
        in_junction = bool(self.route.junction[lo])
        hazards = self._hazards(position, heading, speed, progress, others, exclude=lead_id,
                                ignore_behind=in_junction)
        should_brake = bool(hazards)
        if should_brake:
            desired = 0.0
        self.state = ExpertState(desired, should_slow, should_brake, lead_id, hazards)
        throttle = clamp(self.pid.step(desired - speed), 0.0, float(cfg.max_throttle))
        brake = 0.0
        if desired < 0.1 or speed > desired + float(cfg.brake_margin_mps):
            brake = clamp(float(cfg.brake_gain) * (speed - desired + 1.0), 0.0, 1.0)
            throttle = 0.0
        return Control(steer, throttle, brake).clipped()

    def _light_speed(self, speed: float, progress: float, light_ahead) -> float:
        """Speed that stops before a red light (or a yellow one that can still be stopped for comfortably)."""
        if light_ahead is None or light_ahead[2] == 2:
            return math.inf
        decel = float(self.cfg.light_stop_decel_mps2)
        gap = light_ahead[1] - progress - self.wheelbase / 2.0 - float(self.cfg.light_stop_margin_m)
        if light_ahead[2] == 1 and gap < speed * speed / (2.0 * decel):
            return math.inf  # too close to stop for a yellow: go through
        return math.sqrt(2.0 * decel * max(0.0, gap)) if gap > 0.3 else 0.0

    def _steer(self, position, heading, speed, progress) -> float:
        lookahead = float(self.cfg.lookahead_base_m) + float(self.cfg.lookahead_gain_s) * speed
        target = self.route.points[self.route.at(progress + lookahead)]
        d = target - position
        # Angle to the target, positive to the right (world heading is clockwise positive).
        alpha = math.atan2(d[1], d[0]) - heading
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        dist = max(float(np.hypot(*d)), 1e-3)
        wheel = math.atan2(2.0 * self.wheelbase * math.sin(alpha), dist)
        return float(self.cfg.steer_gain) * wheel / self.max_steer

    def _lead(self, position, heading, speed, progress, others) -> tuple[int | None, float]:
        """The nearest vehicle on the route ahead and the speed that keeps the time gap to it."""
        cfg = self.cfg
        scan = float(cfg.hazard_scan_m)
        lo, hi = self.route.at(progress), self.route.at(progress + scan)
        path = self.route.points[lo:hi + 1]
        best, best_gap, best_speed = None, math.inf, 0.0
        for v in others:
            rel = v.position - position
            if np.hypot(*rel) > scan or len(path) == 0:
                continue
            d = np.linalg.norm(path - v.position[None, :], axis=1)
            i = int(np.argmin(d))
            if d[i] > float(cfg.lead_lateral_tolerance_m) or i == 0:
                continue
            gap = float(self.route.s[lo + i] - progress) - v.LENGTH / 2.0 - self.wheelbase / 2.0
            if gap < best_gap:
                best, best_gap, best_speed = v, gap, float(v.speed)
        if best is None:
            return None, math.inf
        free = max(0.0, best_gap - float(cfg.follow_min_gap_m))
        return int(best.actor_id), max(0.0, min(best_speed + free / float(cfg.follow_time_gap_s),
                                                math.sqrt(2.0 * float(cfg.follow_decel_mps2) * free)))

    @staticmethod
    def _predict(vehicle, times: np.ndarray) -> np.ndarray:
        """Future centres at ``times``: along the vehicle's planned lanes (highway-env), else straight ahead."""
        if hasattr(vehicle, "predict_trajectory_constant_speed") and vehicle.speed > 0.1:
            try:
                return np.asarray(vehicle.predict_trajectory_constant_speed(times)[0], dtype=np.float64)
            except (KeyError, IndexError, ValueError):
                pass
        return vehicle.position[None, :] + vehicle.velocity[None, :] * times[:, None]

    def _hazards(self, position, heading, speed, progress, others, exclude, ignore_behind: bool) -> list[int]:
        """Vehicles whose constant-velocity prediction meets the ego's route-following prediction."""
        cfg = self.cfg
        horizon, radius = float(cfg.hazard_horizon_s), float(cfg.hazard_radius_m)
        step = float(cfg.hazard_time_step_s)
        times = np.arange(step, horizon + 1e-6, step)
        ego_speed = max(speed, float(cfg.hazard_min_speed_mps))
        front = self.wheelbase / 2.0  # predict where our front bumper will be
        ego_pred = self.route.points[self.route.indices(progress + front + ego_speed * times)]
        out = []
        for v in others:
            if v.actor_id == exclude:
                continue
            rel = v.position - position
            if np.hypot(*rel) > float(cfg.hazard_scan_m):
                continue
            forward = np.array([math.cos(heading), math.sin(heading)])
            behind = float(rel @ forward) < 0
            if ignore_behind and behind:
                continue
            pred = self._predict(v, times)
            if np.any(np.linalg.norm(pred - ego_pred, axis=1) < radius):
                # Vehicles behind us driving the same way are the ones that must yield.
                if behind and float(v.velocity @ forward) > 0:
                    continue
                out.append(int(v.actor_id))
        return out
