"""Clip planning: navigation entries -> clip specs (frames, instruction text, notice, split), seeded.

Windowing follows LMDrive's training loader (start jitter, step back for argument-free instructions, +12 frames
for turns, at most 80 source frames sampled every 2nd frame) but is drawn *once*, at pack time, from an RNG
seeded by (pack seed, navigation line), so packing is reproducible and independent of worker scheduling.
Every knob is in ``conf/pack/*.yaml: clips``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from data_tools.lmdrive_source import NavigationEntry
from lad_drive.config import typed
from lad_drive.data.instructions import InstructionError, InstructionTable

_KEY_SAFE = re.compile(r"[^A-Za-z0-9_-]+")


@dataclass(frozen=True)
class ClipConfig:
    interval: int = 2
    max_frames: int = 40
    window_frames: int = 80
    start_jitter: int = 2
    end_jitter: int = 1
    argless_backstep_max: int = 16
    turn_end_extension: int = 12
    min_frames: int = 4
    notice_probability: float = 1.0

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> ClipConfig:
        return typed(cls, cfg, "clips")


@dataclass
class ClipSpec:
    """Everything needed to build one clip sample, decided before any route file is read."""

    key: str
    line: int
    route: str
    route_path: str
    split: str
    town: int
    weather: int
    frames: list[int]
    instruction_id: int
    instruction_rule: str
    instruction_args: list
    instruction: str
    notice: dict | None
    route_frames: int | None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> ClipSpec:
        return cls(**data)


@dataclass
class PlanSkip:
    line: int
    route: str
    reason: str
    detail: str = ""
    key: str = ""


def sample_key(route: str, clip_index: int) -> str:
    """Webdataset key of a clip: route name made dot-free plus a per-route clip counter."""
    return f"{_KEY_SAFE.sub('_', route)}_c{clip_index:04d}"


def sample_window(entry: NavigationEntry, family: str, route_frames: int | None, cfg: ClipConfig,
                  rng: np.random.Generator) -> list[int]:
    """Source frames of the clip (LMDrive's training-time windowing, drawn once)."""
    start = entry.start_frame + int(rng.integers(0, cfg.start_jitter + 1))
    segment_length = entry.end_frame - entry.start_frame
    if not entry.args:
        back_max = min(cfg.argless_backstep_max, max(0, cfg.window_frames - segment_length))
        start = max(0, start - int(rng.integers(0, back_max + 1)))
    end_frame = entry.end_frame + (cfg.turn_end_extension if family == "Turn" else 0)
    end = min(end_frame + 1, start + cfg.window_frames - int(rng.integers(0, cfg.end_jitter + 1)))
    if route_frames is not None:
        end = min(end, route_frames)
    return list(range(start, end, cfg.interval))[: cfg.max_frames]


def _notice_for(entry_notices: list[dict], frames: list[int], table: InstructionTable, cfg: ClipConfig,
                rng: np.random.Generator) -> dict | None:
    draw = float(rng.random())
    if not frames:
        return None
    for notice in sorted(entry_notices, key=lambda n: int(n.get("frame_id", -1))):
        frame = int(notice.get("frame_id", -1))
        if frames[0] <= frame <= frames[-1]:
            if draw >= cfg.notice_probability:
                return None
            try:
                text = table.render(int(notice["instruction_id"]), notice.get("instruction_args"), rng)
            except (InstructionError, KeyError, TypeError, ValueError):
                return None
            offset = int(np.searchsorted(np.asarray(frames), frame, side="left"))
            return {"text": text, "instruction_id": int(notice["instruction_id"]), "frame_offset": offset,
                    "frame_id": frame}
    return None


def plan_clips(
    entries: list[NavigationEntry],
    notices: Mapping[str, list[dict]],
    route_lengths: Mapping[str, int],
    table: InstructionTable,
    cfg: ClipConfig,
    seed: int,
    val_weathers: set[int],
    val_towns: set[int],
) -> tuple[list[ClipSpec], list[PlanSkip]]:
    """Turn navigation entries into clip specs; entries that cannot make a clip become counted skips."""
    specs: list[ClipSpec] = []
    skips: list[PlanSkip] = []
    per_route: dict[str, int] = {}
    for entry in entries:
        clip_index = per_route.get(entry.route, 0)
        per_route[entry.route] = clip_index + 1
        key = sample_key(entry.route, clip_index)
        rng = np.random.default_rng([seed, entry.line])
        if entry.bad_case:
            skips.append(PlanSkip(entry.line, entry.route, "misleading_instruction", "bad_case is True", key))
            continue
        try:
            family = table.family(entry.instruction_id)
            rule = table.rule(entry.instruction_id)
        except InstructionError as exc:
            skips.append(PlanSkip(entry.line, entry.route, "unknown_instruction_id", str(exc), key))
            continue
        route_frames = route_lengths.get(entry.route, entry.route_frames)
        if entry.end_frame < entry.start_frame or entry.start_frame < 0:
            skips.append(PlanSkip(entry.line, entry.route, "invalid_frame_range",
                                  f"start {entry.start_frame} end {entry.end_frame}", key))
            continue
        if route_frames is not None and entry.end_frame >= route_frames:
            skips.append(PlanSkip(entry.line, entry.route, "route_shorter_than_clip",
                                  f"end_frame {entry.end_frame} >= route length {route_frames}", key))
            continue
        frames = sample_window(entry, family, route_frames, cfg, rng)
        if len(frames) < cfg.min_frames:
            skips.append(PlanSkip(entry.line, entry.route, "clip_too_short",
                                  f"{len(frames)} frames < clips.min_frames={cfg.min_frames}", key))
            continue
        try:
            text = table.render(entry.instruction_id, entry.args, rng)
        except InstructionError as exc:
            skips.append(PlanSkip(entry.line, entry.route, "missing_instruction_args", str(exc), key))
            continue
        notice = _notice_for(notices.get(entry.route, []), frames, table, cfg, rng)
        split = "val" if (entry.weather in val_weathers or entry.town in val_towns) else "train"
        specs.append(ClipSpec(key, entry.line, entry.route, entry.route_path, split, entry.town, entry.weather,
                              frames, entry.instruction_id, rule, list(entry.args), text, notice, route_frames))
    return specs, skips
