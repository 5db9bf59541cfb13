"""Recovery demonstrations: short seeded steering pulses added to the expert while it records a route.

An agent trained only on the expert's clean drives never sees itself off the lane centre, so in closed loop a small
drift is never corrected (measured: with the expert driving, the trained model's aim point is within 0.3 m of the
route; driving itself, it leaves the lane on 6 of 8 routes). Noise injection during collection (Codevilla et al.,
"End-to-end driving via conditional imitation learning", 2018; DART) shows the model the expert steering back.

The pulse itself is not a demonstration: the frames whose future it shapes are flagged (``perturbed`` in
``measurements``), and packing drops their waypoint and lateral-label supervision (``data_tools/samples.py``). The
frames after it keep theirs: the expert's way back is what the model should learn. Times are in world ticks.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lad_drive.errors import ConfigError


def _range(cfg: Mapping, key: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in cfg[key])
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"sim.recorder.perturbation.{key} must be a [low, high] pair") from None
    if not 0 <= lo <= hi:
        raise ConfigError(f"sim.recorder.perturbation.{key} must satisfy 0 <= low <= high, got [{lo}, {hi}]")
    return lo, hi


# add: the pulse is added to the expert's steer (the expert keeps steering, so it counters the pulse at once and the
# car hardly leaves the lane centre: measured p90 offset 0.62 m vs 0.55 m clean); replace: the pulse *is* the steer
# while it lasts (the expert is off), so the car really drifts and the frames after it show a real recovery.
PERTURBATION_MODES = ("add", "replace")


class SteeringPerturbation:
    """A seeded schedule of steering pulses: ``offset(tick)`` is the steer to add at that tick (0 between pulses).

    Pulses start ``start_after_s`` into the route, then every ``interval_s`` (uniform in the range) and last
    ``duration_s``; each has a magnitude in ``steer`` (CARLA steer units) and a random sign, with a triangular
    profile so the steering is continuous.
    """

    def __init__(self, cfg: Mapping, tick_s: float, seed: int):
        self.enabled = bool(cfg.get("enabled", False))
        self.mode = str(cfg.get("mode", "add"))
        if self.mode not in PERTURBATION_MODES:
            raise ConfigError(f"sim.recorder.perturbation.mode must be one of {list(PERTURBATION_MODES)}, got {self.mode!r}")
        interval, duration, steer = _range(cfg, "interval_s"), _range(cfg, "duration_s"), _range(cfg, "steer")
        for key, (lo, _) in (("interval_s", interval), ("duration_s", duration)):
            if lo <= 0:
                raise ConfigError(f"sim.recorder.perturbation.{key} must be > 0, got low = {lo}")
        self._pulses: list[tuple[int, int, float]] = []  # (start tick, length in ticks, signed peak)
        if not self.enabled:
            return
        rng = np.random.default_rng(int(seed))
        t = float(cfg.get("start_after_s", 0.0)) + rng.uniform(*interval)
        horizon = float(cfg.get("max_route_s", 3600.0))
        while t < horizon:
            length = max(2, round(rng.uniform(*duration) / tick_s))
            peak = float(rng.uniform(*steer)) * (1.0 if rng.random() < 0.5 else -1.0)
            self._pulses.append((round(t / tick_s), length, peak))
            t += rng.uniform(*interval) + length * tick_s

    def offset(self, tick: int) -> float:
        """The steer added at ``tick``: a triangle rising to the pulse's peak at its middle."""
        for start, length, peak in self._pulses:
            if start <= tick < start + length:
                phase = (tick - start + 0.5) / length
                return peak * (1.0 - abs(2.0 * phase - 1.0))
            if tick < start:
                break
        return 0.0

    def steer(self, expert_steer: float, tick: int) -> tuple[float, bool]:
        """(steer to apply, whether a pulse shaped it) at ``tick`` under the configured mode."""
        offset = self.offset(tick)  # 0 between pulses and when disabled (no pulses scheduled)
        if offset == 0.0:
            return expert_steer, False
        return (offset if self.mode == "replace" else expert_steer + offset), True

    def active(self, tick: int) -> bool:
        return any(start <= tick < start + length for start, length, _ in self._pulses)
