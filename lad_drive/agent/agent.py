"""LADDriveAgent: Observation → Control, shared by the embedded world and the CARLA adapter.

Per tick: preprocess the observation with the packer's functions, encode ONLY the newest frame and run the
Q-Former on it alone (its vision tokens and Q-Former tokens are cached in the frame buffer: a frame's Q-Former
tokens depend only on that frame and the instruction), build the window's features with the training feature
builder (so the ego-status yaw reference is the oldest buffered frame, like the clip start in training), run
``model.predict`` with ``vision_tokens`` and ``frame_queries`` and a per-route seeded generator, take the
highest-confidence trajectory of the newest frame (or, with ``inference.target_margin_m``, the most confident of
the modes heading for the route's target point: :mod:`lad_drive.agent.mode_selection`) and turn it into a control
with the LMDrive PID law.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from lad_drive.agent.frame_buffer import BufferEntry, FrameBuffer
from lad_drive.agent.mode_selection import heading_for, most_confident
from lad_drive.agent.pid import ControlDecision, WaypointController
from lad_drive.agent.preprocess import ObservationPreprocessor
from lad_drive.agent.safety_brake import SafetyBrake
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.errors import ConfigError
from lad_drive.models.inference import prepare_for_inference, resolve_dtype
from lad_drive.sim.types import Control


@dataclass
class TickInfo:
    """What the agent saw and decided at one tick (for logs, BEV frames and tests)."""

    tick: int
    timestamp: float
    instruction: str
    buffer_frames: int
    committed: bool
    reset: bool
    lidar: np.ndarray | None = None  # merged sweep in ego axes
    target_point: np.ndarray | None = None  # [2] route target point, ego frame
    trajectory: np.ndarray | None = None  # [5, 2] selected, ego frame
    modes: np.ndarray | None = None  # [K, 5, 2]
    mode_scores: np.ndarray | None = None  # [K]
    action_probs: np.ndarray | None = None  # [6]
    heading_correction: float | None = None  # rad, model.heading_head's turn of the trajectory (None without one)
    decision: ControlDecision | None = None
    control: Control | None = None
    safety_brake: bool = False  # the LiDAR guard braked this tick (agent.safety_brake)
    kerb_avoided: bool = False  # the chosen mode headed into a kerb and a clear one was driven (agent.kerb_avoidance)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class LADDriveAgent:
    """A sensor-only driving agent around a LAD-Drive model (or the regression baseline, K = 1)."""

    def __init__(self, model: torch.nn.Module, builder: ClipFeatureBuilder, preprocessor: ObservationPreprocessor,
                 agent_cfg: Any):
        self.model = model.eval()
        self.builder = builder
        self.preprocessor = preprocessor
        self.cfg = agent_cfg
        try:
            buffer_cfg, inference = agent_cfg["buffer"], agent_cfg["inference"]
            self.controller = WaypointController(agent_cfg["controller"])
            self.safety_brake = SafetyBrake.from_config(agent_cfg.get("safety_brake"))
            self.kerb_avoidance = SafetyBrake.from_config(agent_cfg.get("kerb_avoidance"), "kerb_avoidance")
            self.initial_brake_ticks = int(agent_cfg["controller"]["initial_brake_ticks"])
            self.buffer = FrameBuffer(buffer_cfg["max_frames"], buffer_cfg["frame_interval_s"])
            self.reset_on_instruction_change = bool(buffer_cfg["reset_on_instruction_change"])
            self.tick_s = float(inference["tick_s"])
            self.base_seed = int(inference["seed"])
            self.autocast_bf16 = bool(inference["autocast_bf16"])
            self.cache_frame_queries = bool(inference["cache_frame_queries"])
            head_dtype = resolve_dtype(str(inference["head_dtype"]), "agent.inference.head_dtype")
            decoder_dtype = resolve_dtype(str(inference["decoder_dtype"]), "agent.inference.decoder_dtype")
            pack_weights = bool(inference["pack_weights"])
            margin = inference["target_margin_m"]
            self.target_margin_m = None if margin is None else float(margin)
            drivable = {"filter_modes": inference.get("drivable_filter"),
                        "threshold": inference.get("drivable_threshold")}
            self.device = _device(str(inference["device"]))
            threads = int(inference["num_threads"])
        except KeyError as exc:
            raise ConfigError(f"agent config lacks {exc.args[0]!r} (see conf/agent/default.yaml)") from None
        if self.tick_s <= 0:
            raise ConfigError(f"agent.inference.tick_s must be > 0, got {self.tick_s}")
        if self.target_margin_m is not None and self.target_margin_m < 0:
            raise ConfigError(f"agent.inference.target_margin_m must be >= 0 or null, got {self.target_margin_m}")
        if threads > 0:
            torch.set_num_threads(threads)
        if self.buffer.max_frames > builder.max_frames:
            raise ConfigError(
                f"agent.buffer.max_frames={self.buffer.max_frames} exceeds the model's data.features.max_frames="
                f"{builder.max_frames}: the model never saw windows that long"
            )
        for name, value in drivable.items():  # the checkpoint's drivable-area filter, overridden per run
            if value is None:
                continue
            head = getattr(self.model, "drivable_head", None)
            if head is None:
                raise ConfigError("agent.inference.drivable_filter / drivable_threshold is set "
                                  "but the model has no model.drivable_head")
            setattr(head, name, type(getattr(head, name))(value))
        self.model.to(self.device)
        # Heads only (benchmarks/decoder_latency.py times each combination); trajectories come back in float32.
        prepare_for_inference(self.model, head_dtype, decoder_dtype, pack_weights)
        self.generator = torch.Generator(device=self.device)
        self.noise_seed = self.base_seed
        self.reset(self.base_seed)

    # --- episode control ----------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        """Start a new route: empty history, fresh PID state, diffusion noise reseeded (log ``noise_seed``)."""
        self.buffer.reset()
        self.controller.reset()
        self.noise_seed = self.base_seed if seed is None else int(seed)
        self.generator.manual_seed(self.noise_seed)
        self._instruction_key: tuple | None = None
        self._ticks = 0
        self.last: TickInfo | None = None

    # --- one tick -----------------------------------------------------------------------------------------

    def _autocast(self):
        if self.autocast_bf16 and self.device.type == "cpu":
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _to_device(self, features: dict) -> dict:
        return {k: v.to(self.device) if isinstance(v, torch.Tensor) else v for k, v in features.items()}

    @torch.inference_mode()
    def encode(self, frame: dict, instruction: str) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Vision tokens [N, C] of one preprocessed frame (the only encoder call of a tick) and, with
        ``inference.cache_frame_queries``, its Q-Former tokens [Q, H] under ``instruction`` (else None)."""
        features = self._to_device(self.builder.features_from_frames([frame], instruction))
        with self._autocast():
            tokens = self.model.encode_frames(features).float()  # float32, as the buffer hands them to predict
            queries = None
            if self.cache_frame_queries:
                queries = self.model.frame_queries({**features, "vision_tokens": tokens})[0, 0]
        return tokens[0, 0], queries

    @torch.inference_mode()
    def _requery(self, instruction: str) -> None:
        """Recompute every buffered frame's Q-Former tokens under a new instruction (only when the history is
        kept across an instruction change: ``buffer.reset_on_instruction_change: false``)."""
        entries = self.buffer.entries
        features = self._to_device(self.builder.features_from_frames([e.as_frame() for e in entries], instruction))
        with self._autocast():
            queries = self.model.frame_queries(features)[0]
        for entry, row in zip(entries, queries):
            entry.frame_queries = row

    @torch.inference_mode()
    def predict(self, instruction: str) -> dict:
        """``model.predict`` on the buffered window; numpy outputs of the newest frame."""
        features = self._to_device(self.builder.features_from_frames(self.buffer.frames(), instruction))
        queries = self.buffer.frame_queries() if self.cache_frame_queries else None
        if queries is not None:
            features["frame_queries"] = queries.to(self.device)
        with self._autocast():
            out = self.model.predict(features, generator=self.generator, last_frame_only=True)
        result = {"trajectory": out["trajectory"][0, -1].float().cpu().numpy()}
        for key in ("modes", "mode_scores", "action_probs", "heading_correction"):
            if key in out and out[key] is not None:
                result[key] = out[key][0, -1].float().cpu().numpy()
        return result

    def step(self, obs: Any, timestamp: float | None = None) -> Control:
        """Drive one tick. ``timestamp`` (s) defaults to ``obs.tick * inference.tick_s``."""
        timestamp = float(obs.tick) * self.tick_s if timestamp is None else float(timestamp)
        instruction = str(obs.instruction_text)
        key = (int(obs.instruction_id), instruction)
        changed = key != self._instruction_key
        reset = self._instruction_key is not None and changed and self.reset_on_instruction_change
        if reset:
            self.buffer.reset()
        elif self.cache_frame_queries and len(self.buffer) and changed:
            self._requery(instruction)  # the kept history's cached Q-Former tokens were for the old instruction
        self._instruction_key = key

        frame = self.preprocessor.frame(obs)
        tokens, queries = self.encode(frame, instruction)
        committed = self.buffer.push(
            BufferEntry(tokens, float(frame["speed"]), float(frame["yaw"]), frame["target_point"], timestamp,
                        frame_queries=queries)
        )
        info = TickInfo(self._ticks, timestamp, instruction, len(self.buffer), committed, reset, frame.get("lidar"),
                        frame["target_point"])
        self._ticks += 1

        if info.tick < self.initial_brake_ticks:
            info.control = Control(steer=0.0, throttle=0.0, brake=1.0)
            self.last = info
            return info.control

        prediction = self.predict(instruction)
        info.trajectory = prediction["trajectory"]  # the highest-confidence mode of this tick (the paper's argmax)
        info.modes = prediction.get("modes")
        info.mode_scores = prediction.get("mode_scores")
        allowed = None  # the modes the target-point selection lets the car drive (None: the model's argmax)
        if self.target_margin_m is not None and info.modes is not None and len(info.modes) > 1:
            allowed = heading_for(info.modes, info.target_point, self.target_margin_m)
            info.trajectory = info.modes[most_confident(info.mode_scores, allowed)]
        info.action_probs = prediction.get("action_probs")
        if "heading_correction" in prediction:
            info.heading_correction = float(prediction["heading_correction"])
        lidar, speed = frame.get("lidar"), float(frame["speed"])
        info.safety_brake = self.safety_brake.obstacle_ahead(lidar, info.trajectory, speed)
        if not info.safety_brake and self.kerb_avoidance.obstacle_ahead(lidar, info.trajectory, speed):
            self._avoid_kerb(info, allowed, lidar, speed)
        info.decision = self.controller.step(info.trajectory, speed)
        if info.safety_brake:
            info.decision = replace(info.decision, throttle=0.0, brake=self.controller.brake_value,
                                    braking=True)
        info.control = Control(info.decision.steer, info.decision.throttle, info.decision.brake).clipped()
        self.last = info
        return info.control

    def _avoid_kerb(self, info: TickInfo, allowed: np.ndarray | None, lidar: np.ndarray, speed: float) -> None:
        """The chosen mode heads into a kerb: drive the most confident allowed mode whose corridor holds neither
        kerb-high returns nor the brake's obstacles; none clear, the choice stands."""
        if info.modes is None or len(info.modes) < 2:
            return
        allowed = np.ones(len(info.modes), bool) if allowed is None else allowed
        clear = np.array([ok and not self.kerb_avoidance.obstacle_ahead(lidar, mode, speed)
                          and not self.safety_brake.obstacle_ahead(lidar, mode, speed)
                          for ok, mode in zip(allowed, info.modes)])
        if clear.any():
            info.trajectory = info.modes[most_confident(info.mode_scores, clear)]
            info.kerb_avoided = True
