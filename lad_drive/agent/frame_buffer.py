"""The agent's history: ONE buffer of per-frame entries (vision tokens + ego state + timestamp), trimmed together.

It reproduces the training layout instead of upstream's (quirks #6-#8 in the reference): committed frames are
``frame_interval_s`` apart (0.2 s, as in the clips), at most ``max_frames`` (40 = 8 s) are kept, and the newest
tick is always the last entry — it replaces the previous *provisional* tail until a full interval has passed since
the last committed frame. Tokens, speed, yaw and target point live in the same entry, so an instruction change
(``reset``) or the 40-frame trim can never misalign them, and the ego-status yaw reference is the oldest entry,
exactly like the clip start in training (``lad_drive.data.features.ego_status``). An entry may also carry the
frame's Q-Former tokens, which depend only on that frame and the instruction, so they are cached with it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from lad_drive.errors import ConfigError

# Two timestamps closer than this count as simultaneous (float noise of tick * dt).
_TIME_EPS_S = 1e-6


@dataclass
class BufferEntry:
    """One frame of history in the form ``ClipFeatureBuilder.features_from_frames`` consumes."""

    vision_tokens: torch.Tensor  # [N, C] encoder tokens of this frame (computed once, when it arrived)
    speed: float  # m/s
    yaw: float  # rad, CCW positive, any fixed reference (the builder takes differences to the oldest entry)
    target_point: np.ndarray  # [2], route target point in this frame's ego frame
    timestamp: float  # s, simulation time
    provisional: bool = False  # the newest tick, not (yet) a committed 0.2 s frame
    # [Q, H] the Q-Former's LLM tokens of this frame under the buffer's instruction (computed once, when it
    # arrived; None when the agent does not cache them): they depend only on this frame and the instruction
    frame_queries: torch.Tensor | None = None

    def as_frame(self) -> dict:
        return {
            "vision_tokens": self.vision_tokens,
            "speed": self.speed,
            "yaw": self.yaw,
            "target_point": self.target_point,
        }


class FrameBuffer:
    """History window of at most ``max_frames`` entries, committed every ``frame_interval_s``, newest last."""

    def __init__(self, max_frames: int, frame_interval_s: float):
        if int(max_frames) < 1:
            raise ConfigError(f"agent.buffer.max_frames must be >= 1, got {max_frames}")
        if float(frame_interval_s) <= 0:
            raise ConfigError(f"agent.buffer.frame_interval_s must be > 0, got {frame_interval_s}")
        self.max_frames = int(max_frames)
        self.frame_interval_s = float(frame_interval_s)
        self._entries: deque[BufferEntry] = deque(maxlen=self.max_frames)

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def entries(self) -> list[BufferEntry]:
        return list(self._entries)

    def reset(self) -> None:
        """Forget the whole history (instruction change, new route)."""
        self._entries.clear()

    def _last_committed_time(self) -> float | None:
        for entry in reversed(self._entries):
            if not entry.provisional:
                return entry.timestamp
        return None

    def push(self, entry: BufferEntry) -> bool:
        """Add the newest tick; returns True when it became a committed frame.

        A provisional tail is replaced by the next tick; the tick is committed when at least one frame interval
        has passed since the last committed frame (or the buffer has none).
        """
        if self._entries and self._entries[-1].provisional:
            self._entries.pop()
        last = self._last_committed_time()
        if last is not None and entry.timestamp + _TIME_EPS_S < last:
            raise ValueError(f"frame buffer: time went backwards ({entry.timestamp} < {last}); reset the agent")
        committed = last is None or entry.timestamp - last >= self.frame_interval_s - _TIME_EPS_S
        entry.provisional = not committed
        self._entries.append(entry)
        return committed

    def frames(self) -> list[dict]:
        """Oldest first, as the per-frame dicts of ``features_from_frames``."""
        return [entry.as_frame() for entry in self._entries]

    def frame_queries(self) -> torch.Tensor | None:
        """[1, T, Q, H], oldest first, the cached Q-Former tokens of every entry (None unless all have them)."""
        if not self._entries or any(entry.frame_queries is None for entry in self._entries):
            return None
        return torch.stack([entry.frame_queries for entry in self._entries])[None]

    def timestamps(self) -> np.ndarray:
        return np.array([entry.timestamp for entry in self._entries], dtype=np.float64)
