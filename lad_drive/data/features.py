"""Model inputs (features) and supervision (targets) from one clip — contract C2 in docs/architecture.md.

Training (data module workers) and the closed-loop agent both go through :class:`ClipFeatureBuilder`, so image
normalisation, LiDAR padding, ego status and tokenisation cannot drift between the two. The builder sees a C1 clip
dict (``lad_drive.data.read_clips``); the agent turns its frame buffer into the same dict with
:meth:`ClipFeatureBuilder.features_from_frames`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from lad_drive.config import select
from lad_drive.constants import (
    CAMERA_VIEWS,
    IMAGENET_MEAN,
    IMAGENET_STD,
    NUM_WAYPOINTS,
    ROAD_BEV_CELLS,
)
from lad_drive.data.frames import wrap_angle
from lad_drive.data.yaw_rotation import choose_offset, rotate_clip, view_focal_lengths, yaw_offsets
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed

EGO_STATUS_DIM = 3  # speed, sin Δyaw, cos Δyaw
# Which frames of a clip make a sample (``data.features.train_window`` / ``eval_window``):
#   head       the first ``max_frames`` frames (one sample per clip; frames after them are never seen)
#   random_end one window of up to ``max_frames`` frames ending at a uniformly drawn frame (training)
#   chunks     consecutive windows of ``max_frames`` frames ending at the last frame (every frame once; eval)
WINDOW_POLICIES = ("head", "random_end", "chunks")


def ego_status(speed: Sequence[float] | np.ndarray, yaw: Sequence[float] | np.ndarray) -> np.ndarray:
    """``[T, 3]`` = (speed, sin Δyaw, cos Δyaw), Δyaw = yaw_t − yaw of the window's first frame.

    The one definition used by the dataset (window = clip) and by the agent (window = its buffer, oldest frame
    first): upstream used the window start in training but the current frame at inference (quirk #6).
    """
    speed = np.asarray(speed, dtype=np.float64).reshape(-1)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if speed.shape != yaw.shape:
        raise ValueError(f"ego_status: speed {speed.shape} and yaw {yaw.shape} differ in length")
    if yaw.size == 0:
        return np.zeros((0, EGO_STATUS_DIM), dtype=np.float32)
    dyaw = np.asarray(wrap_angle(yaw - yaw[0]), dtype=np.float64).reshape(-1)
    return np.stack([speed, np.sin(dyaw), np.cos(dyaw)], axis=-1).astype(np.float32)


def tokenize_instruction(tokenizer: Any, text: str, max_tokens: int) -> list[int]:
    """Token ids of ``text``, truncated to ``max_tokens``.

    Accepts the model's tokenizers (``encode_batch(texts) -> (ids, mask)``, lad_drive.models.tokenizer) and plain
    Hugging Face tokenizers (``tokenizer(text)["input_ids"]``).
    """
    if tokenizer is None:
        raise ConfigError("ClipFeatureBuilder needs the model's tokenizer (model.tokenizer) to tokenise instructions")
    if hasattr(tokenizer, "encode_batch"):
        ids, mask = tokenizer.encode_batch([text])
        return [int(i) for i in ids[0][mask[0]].tolist()][:max_tokens]
    ids = tokenizer(text, truncation=True, max_length=max_tokens)["input_ids"]
    if isinstance(ids, torch.Tensor):
        ids = ids.reshape(-1).tolist()
    elif ids and isinstance(ids[0], list):  # batched output for a single string
        ids = ids[0]
    return [int(i) for i in ids][:max_tokens]


class ClipFeatureBuilder:
    """Turn a C1 clip into model features and targets (unbatched tensors, first dim = frames or tokens).

    ``cfg`` is the ``data.features`` config node (see conf/data/*.yaml): ``cameras``, ``image_sizes``,
    ``lidar_max_points``, ``max_instruction_tokens``, ``max_frames``, ``seed`` and ``augment``
    (``scale_jitter: [lo, hi]`` — LMDrive's RandomResize range, which upstream configured but never applied).
    ``train=True`` enables augmentation; validation and the agent are deterministic. ``camera_sizes`` (the packed
    views' sizes, from the shard manifest) is needed only to yaw-rotate camera images (``augment.yaw``).
    """

    def __init__(self, cfg: Any, tokenizer: Any = None, train: bool = False, camera_sizes: Any = None):
        self.cameras: tuple[str, ...] = tuple(select(cfg, "cameras", CAMERA_VIEWS))
        unknown = [c for c in self.cameras if c not in CAMERA_VIEWS]
        if unknown:
            raise ConfigError(f"data.features.cameras: unknown view(s) {unknown}; choose from {list(CAMERA_VIEWS)}")
        sizes = select(cfg, "image_sizes", {}) or {}
        self.image_sizes: dict[str, tuple[int, int] | None] = {}
        for view in self.cameras:
            size = select(sizes, view)
            self.image_sizes[view] = None if size is None else (int(size[0]), int(size[1]))
        self.lidar_max_points = int(select(cfg, "lidar_max_points", 40000))
        self.use_lidar = bool(select(cfg, "use_lidar", True)) and self.lidar_max_points > 0
        self.max_instruction_tokens = int(select(cfg, "max_instruction_tokens", 64))
        self.max_frames = int(select(cfg, "max_frames", 40))
        self.seed = int(select(cfg, "seed", 0))
        key = "train_window" if train else "eval_window"
        self.window = str(select(cfg, key, "random_end" if train else "chunks"))
        if self.window not in WINDOW_POLICIES or (train and self.window == "chunks"):
            allowed = [p for p in WINDOW_POLICIES if not (train and p == "chunks")]
            raise ConfigError(f"data.features.{key} must be one of {allowed}, got {self.window!r}")
        augment = select(cfg, "augment", {}) or {}
        jitter = select(augment, "scale_jitter")
        self.scale_jitter: tuple[float, float] | None = None
        if bool(select(augment, "enabled", False)) and jitter is not None:
            lo, hi = float(jitter[0]), float(jitter[1])
            if not 0 < lo <= hi:
                raise ConfigError(f"data.features.augment.scale_jitter must be 0 < lo <= hi, got {list(jitter)}")
            self.scale_jitter = (lo, hi)
        self.yaw_offsets = yaw_offsets(cfg)
        yaw_cfg = select(augment, "yaw", {}) or {}
        self.yaw_probability = float(select(yaw_cfg, "probability", 0.0) or 0.0)
        self.yaw_focal_px = None
        if self.yaw_offsets and camera_sizes is not None:
            self.yaw_focal_px = view_focal_lengths(camera_sizes, float(select(yaw_cfg, "camera_fov_deg", 100.0)))
        self.tokenizer = tokenizer
        self.train = train
        self._mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float32).view(1, 3, 1, 1)
        self._std = torch.tensor(IMAGENET_STD, dtype=torch.float32).view(1, 3, 1, 1)

    @property
    def pad_token_id(self) -> int:
        """Id used to pad instructions in a batch (the tokenizer's pad token, else 0)."""
        pad = getattr(self.tokenizer, "pad_id", None)
        if pad is None:
            pad = getattr(self.tokenizer, "pad_token_id", None)
        return int(pad) if pad is not None else 0

    # --- features -----------------------------------------------------------------------------------------

    def num_frames(self, clip: Mapping[str, Any]) -> int:
        return min(len(clip["speed"]), self.max_frames)

    def windows(self, clip: Mapping[str, Any], generator: torch.Generator | None = None) -> list[tuple[int, int]]:
        """``[start, end)`` frame ranges of the samples this clip makes under the builder's window policy.

        The closed-loop agent predicts at *every* frame of an instruction from the window of (up to
        ``max_frames``) frames that ends there, so training draws windows ending anywhere in the clip and
        evaluation covers every frame; ``head`` keeps the first frames only (what LMDrive's loader did).
        """
        n, w = len(clip["speed"]), self.max_frames
        if n == 0:
            raise ValueError(f"clip {clip.get('key', '?')!r} has no frames")
        if self.window == "head":
            return [(0, min(n, w))]
        if self.window == "random_end":
            end = int(torch.randint(0, n, (1,), generator=generator)) + 1
            return [(max(0, end - w), end)]
        ends = range(n, 0, -w)
        return sorted((max(0, e - w), e) for e in ends)

    def window_clips(self, clip: Mapping[str, Any], generator: torch.Generator | None = None):
        """``(start, window clip)`` for every window of :meth:`windows` (what the data module and the evaluation
        turn into samples)."""
        for start, end in self.windows(clip, generator):
            yield start, window_clip(clip, start, end)

    def maybe_rotate(self, clip: Mapping[str, Any], generator: torch.Generator | None) -> Mapping[str, Any]:
        """In training, with probability ``augment.yaw.probability``, the clip seen with the car's heading turned by
        one of ``augment.yaw.offsets_deg`` (lad_drive.data.yaw_rotation): the road at an angle and the expert's
        path back to it. Validation and the agent never rotate."""
        if not (self.train and self.yaw_offsets):
            return clip
        draw, pick = (float(v) for v in torch.rand(2, generator=generator))
        index = choose_offset(self.yaw_offsets, self.yaw_probability, draw, pick)
        if index is None:
            return clip
        return rotate_clip(clip, math.radians(self.yaw_offsets[index]), self.yaw_focal_px, token_index=index)

    def features(self, clip: Mapping[str, Any], generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Model inputs of one clip; keys and shapes of contract C2 without the batch dimension."""
        t = self.num_frames(clip)
        if t == 0:
            raise ValueError(f"clip {clip.get('key', '?')!r} has no frames")
        out: dict[str, torch.Tensor] = {}
        if "vision_tokens" in clip:
            out["vision_tokens"] = torch.as_tensor(np.asarray(clip["vision_tokens"][:t]), dtype=torch.float32)
        else:
            gen = (generator if generator is not None else self._augment_generator(clip)) if self.train else None
            for view in self.cameras:
                out[f"rgb_{view}"] = self._images(np.asarray(clip[f"rgb_{view}"][:t]), view, gen)
            if self.use_lidar:
                out["lidar"], out["lidar_num_points"] = self._lidar(clip["lidar"][:t], clip.get("key", ""))
        out["ego_status"] = torch.from_numpy(ego_status(clip["speed"][:t], clip["yaw"][:t]))
        out["target_point"] = torch.as_tensor(np.asarray(clip["target_point"][:t], dtype=np.float32).reshape(t, 2))
        out["frame_mask"] = torch.ones(t, dtype=torch.bool)
        ids = tokenize_instruction(self.tokenizer, str(clip.get("instruction", "")), self.max_instruction_tokens)
        if not ids:
            ids = [self.pad_token_id]
        out["instruction_ids"] = torch.tensor(ids, dtype=torch.long)
        out["instruction_mask"] = torch.ones(len(ids), dtype=torch.bool)
        return out

    def _augment_generator(self, clip: Mapping[str, Any]) -> torch.Generator | None:
        if not (self.train and self.scale_jitter):
            return None
        # Fresh randomness per call in training (worker seeds come from seed_everything(workers=True)).
        gen = torch.Generator()
        gen.manual_seed(int(torch.randint(0, 2**31 - 1, (1,)).item()))
        return gen

    def _images(self, frames: np.ndarray, view: str, generator: torch.Generator | None) -> torch.Tensor:
        """uint8 [T,H,W,3] -> ImageNet-normalised float [T,3,H,W] at the configured size (+ scale jitter)."""
        if frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"rgb_{view}: expected uint8 [T,H,W,3], got shape {frames.shape}")
        x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div_(255.0)
        size = self.image_sizes.get(view)
        if size is not None and tuple(x.shape[-2:]) != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
        x = (x - self._mean) / self._std
        if generator is not None and self.scale_jitter is not None:
            lo, hi = self.scale_jitter
            scale = lo + (hi - lo) * float(torch.rand((), generator=generator))
            x = scale_about_centre(x, scale)
        return x.contiguous()

    def _lidar(self, clouds: Sequence[np.ndarray], key: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Shuffle (seeded by clip key and frame) and zero-pad/truncate every cloud to ``lidar_max_points``."""
        p = self.lidar_max_points
        out = np.zeros((len(clouds), p, 4), dtype=np.float32)
        counts = np.zeros(len(clouds), dtype=np.int64)
        for i, cloud in enumerate(clouds):
            pts = np.asarray(cloud, dtype=np.float32).reshape(-1, 4)
            rng = np.random.default_rng(stable_seed(self.seed, key, i))
            pts = pts[rng.permutation(len(pts))[:p]]
            out[i, : len(pts)] = pts
            counts[i] = len(pts)
        return torch.from_numpy(out), torch.from_numpy(counts)

    # --- targets ------------------------------------------------------------------------------------------

    def targets(self, clip: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Supervision of one clip: waypoints, masks, actions, the end-of-instruction flag, the heading offset
        of a yaw-rotated window (what ``model.heading_head`` learns) and the drivable area around the car
        (``model.drivable_head``'s)."""
        t = self.num_frames(clip)
        waypoints = np.asarray(clip["waypoints"][:t], dtype=np.float32).reshape(t, NUM_WAYPOINTS, 2)
        mask = np.asarray(clip.get("waypoint_mask", np.ones((t, NUM_WAYPOINTS), bool))[:t], dtype=bool)
        lateral = np.asarray(clip.get("lateral_action", np.full(t, -1))[:t], dtype=np.int64)
        longitudinal = np.asarray(clip.get("longitudinal_action", np.full(t, -1))[:t], dtype=np.int64)
        end_flag = np.zeros(t, dtype=np.int64)
        end_flag[-1] = 1
        heading_offset = np.full(t, float(clip.get("yaw_offset", 0.0)), dtype=np.float32)
        road = clip.get("road_bev")
        road = np.full((t, ROAD_BEV_CELLS, ROAD_BEV_CELLS), np.nan, np.float32) if road is None else \
            np.asarray(road[:t], dtype=np.float32)
        return {
            "waypoints": torch.from_numpy(np.ascontiguousarray(waypoints)),
            "waypoint_mask": torch.from_numpy(mask.reshape(t, NUM_WAYPOINTS)),
            "lateral_action": torch.from_numpy(lateral),
            "longitudinal_action": torch.from_numpy(longitudinal),
            "end_flag": torch.from_numpy(end_flag),
            "heading_offset": torch.from_numpy(heading_offset),  # the yaw augmentation's δ (rad), 0 when unrotated
            "road_bev": torch.from_numpy(np.ascontiguousarray(road)),  # drivable area (1 = road; NaN: unknown)
        }

    def sample(self, clip: Mapping[str, Any], generator: torch.Generator | None = None) -> dict[str, Any]:
        """``{"key", "instruction", "features", "targets"}`` — what the data module hands to :func:`collate_clips`."""
        return {"key": str(clip.get("key", "")), "instruction": str(clip.get("instruction", "")),
                "features": self.features(clip, generator), "targets": self.targets(clip)}

    # --- the agent's path ---------------------------------------------------------------------------------

    def clip_from_frames(self, frames: Sequence[Mapping[str, Any]], instruction: str) -> dict[str, Any]:
        """Stack a buffer of per-frame dicts (oldest first) into a C1-shaped clip (only the input keys).

        Each frame carries ``rgb_<view>`` uint8 [H,W,3] (pack-time crops), ``lidar`` float32 [N,4] (ego axes),
        ``speed`` (m/s), ``yaw`` (rad, CCW, any fixed reference) and ``target_point`` [2] (ego frame); or
        ``vision_tokens`` [N,C] when the agent caches encoder outputs.
        """
        frames = list(frames)[-self.max_frames :]
        if not frames:
            raise ValueError("features_from_frames: the frame buffer is empty")
        clip: dict[str, Any] = {
            "key": "agent",
            "instruction": instruction,
            "speed": np.array([float(f["speed"]) for f in frames], dtype=np.float32),
            "yaw": np.array([float(f["yaw"]) for f in frames], dtype=np.float64),
            "target_point": np.stack([np.asarray(f["target_point"], dtype=np.float32) for f in frames]),
        }
        if all("vision_tokens" in f for f in frames):
            clip["vision_tokens"] = np.stack([np.asarray(f["vision_tokens"], dtype=np.float32) for f in frames])
            return clip
        for view in self.cameras:
            clip[f"rgb_{view}"] = np.stack([np.asarray(f[f"rgb_{view}"], dtype=np.uint8) for f in frames])
        if self.use_lidar:
            clip["lidar"] = [np.asarray(f["lidar"], dtype=np.float32) for f in frames]
        return clip

    def features_from_frames(self, frames: Sequence[Mapping[str, Any]], instruction: str) -> dict[str, torch.Tensor]:
        """Features of the agent's buffer as a batch of one (ready for ``model.predict``)."""
        from lad_drive.data.collate import collate_features

        return collate_features([self.features(self.clip_from_frames(frames, instruction))], self.pad_token_id)


def window_clip(clip: Mapping[str, Any], start: int, end: int) -> dict[str, Any]:
    """The clip restricted to frames ``[start, end)``: every per-frame array or list is sliced (the rest, e.g.
    key, instruction and route, is shared); the identity for the whole clip."""
    n = len(clip["speed"])
    if (start, end) == (0, n):
        return dict(clip)
    if not 0 <= start < end <= n:
        raise ValueError(f"window [{start}, {end}) outside the clip's {n} frames")
    return {k: v[start:end] if isinstance(v, (np.ndarray, list)) and len(v) == n else v for k, v in clip.items()}


def scale_about_centre(images: torch.Tensor, scale: float) -> torch.Tensor:
    """Zoom [T,C,H,W] by ``scale`` about the image centre, keeping the size (crop when > 1, zero-pad when < 1).

    Zero after normalisation is the ImageNet mean colour, so padding adds no artificial edges in colour.
    """
    h, w = images.shape[-2:]
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    if (nh, nw) == (h, w):
        return images
    resized = F.interpolate(images, size=(nh, nw), mode="bilinear", align_corners=False)
    if nh >= h and nw >= w:
        top, left = (nh - h) // 2, (nw - w) // 2
        return resized[..., top : top + h, left : left + w]
    out = images.new_zeros(images.shape)
    ch, cw = min(nh, h), min(nw, w)
    st, sl = (nh - ch) // 2, (nw - cw) // 2
    dt, dl = (h - ch) // 2, (w - cw) // 2
    out[..., dt : dt + ch, dl : dl + cw] = resized[..., st : st + ch, sl : sl + cw]
    return out
