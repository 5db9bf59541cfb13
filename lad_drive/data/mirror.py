"""Left-right mirroring of a whole clip: sensors, ego motion, targets and the instruction, consistently.

Why: the action head confuses the two sides (measured on the tiny recipe: LEFT read as RIGHT on half its frames,
CHANGELANERIGHT as CHANGELANELEFT), because left and right differ only in one instruction word and the small data
set shows each side a few dozen times. A mirrored clip is the same drive with the other side in every part of it
(cameras flipped and left/right views swapped, LiDAR and waypoints with y negated, yaw negated, LEFT <-> RIGHT in
the labels and the words), so every turn also teaches the opposite turn and the only cue for the side left is the
instruction. The world drives on the right; a mirrored clip drives on the left (documented in docs/data.md).

Works on C1 clips (``lad_drive.data.read_clips``) and on feature-cache clips, whose encoder tokens of the mirrored
sensors are cached beside the plain ones (``vision_tokens_mirrored``: the encoder is not equivariant to a flip).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from lad_drive.constants import LATERAL_ACTIONS
from lad_drive.errors import ConfigError

MIRRORED_TOKENS = "vision_tokens_mirrored"
# Lateral action index -> its mirror (LEFT <-> RIGHT, CHANGELANELEFT <-> CHANGELANERIGHT; also CARLA RoadOption - 1).
_SIDE_SWAP = {"LEFT": "RIGHT", "RIGHT": "LEFT", "CHANGELANELEFT": "CHANGELANERIGHT", "CHANGELANERIGHT": "CHANGELANELEFT"}
LATERAL_MIRROR = np.array([LATERAL_ACTIONS.index(_SIDE_SWAP.get(a, a)) for a in LATERAL_ACTIONS], dtype=np.int64)
_SIDE_WORDS = re.compile(r"\b(left|right|Left|Right|LEFT|RIGHT)\b")
_WORD_MIRROR = {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT"}
# Camera views that trade places under the mirror; the others flip in place.
_VIEW_SWAP = {"left": "right", "right": "left"}


def mirror_instruction(text: str) -> str:
    """The same instruction for the other side: every 'left' becomes 'right' and back (case kept)."""
    return _SIDE_WORDS.sub(lambda m: _WORD_MIRROR[m.group(0)], text)


def mirrorable(clip: Mapping[str, Any]) -> bool:
    """Whether the mirrored clip is still true: its instruction names a side (which the mirror swaps), or its labels
    have none. "Use the third exit of the roundabout" under LEFT labels is not: mirrored, the text stays and the
    label becomes RIGHT, a contradiction only the (mirrored) picture could resolve."""
    text = str(clip.get("instruction", ""))
    if mirror_instruction(text) != text:
        return True
    labels = np.asarray(clip.get("lateral_action", []), dtype=np.int64)
    sided = labels[labels >= 0]
    return not np.any(LATERAL_MIRROR[sided] != sided)


def mirror_lateral(labels: np.ndarray) -> np.ndarray:
    """Lateral action indices of the mirrored drive; negative values (unknown) stay as they are."""
    labels = np.asarray(labels, dtype=np.int64)
    return np.where(labels >= 0, LATERAL_MIRROR[np.clip(labels, 0, None)], labels)


def _negate_y(array: np.ndarray) -> np.ndarray:
    out = np.array(array, copy=True)
    out[..., 1] = -out[..., 1]
    return out


def _mirror_actors(boxes: np.ndarray) -> np.ndarray:
    """Actor rows (x, y, yaw, length, width, speed, kind) in the ego frame: y and yaw change sign."""
    out = np.array(boxes, copy=True)
    if out.size:
        out[:, 1] = -out[:, 1]
        out[:, 2] = -out[:, 2]
    return out


def mirror_clip(clip: Mapping[str, Any], supervise_trajectory: bool = True) -> dict[str, Any]:
    """The clip of the mirrored drive (a new dict; the input is not modified).

    ``supervise_trajectory=False`` clears its waypoint mask: the mirrored drive then teaches the action head only,
    and the trajectory decoder keeps learning the world's right-hand driving."""
    out = dict(clip)
    if not supervise_trajectory and "waypoint_mask" in clip:
        out["waypoint_mask"] = np.zeros_like(np.asarray(clip["waypoint_mask"], dtype=bool))
    for name in ("waypoints", "target_point", "route_ahead"):
        if name in clip:
            out[name] = _negate_y(clip[name])
    if clip.get("road_bev") is not None:  # columns are y from -16 to +16 m: reversing them negates y
        out["road_bev"] = np.ascontiguousarray(np.asarray(clip["road_bev"])[..., ::-1])
    for name in ("yaw", "yaw_rate"):
        if name in clip:
            out[name] = -np.asarray(clip[name])
    if "lateral_action" in clip:
        out["lateral_action"] = mirror_lateral(clip["lateral_action"])
    if "gt_command" in clip:  # CARLA RoadOption (1-6; VOID = -1): the lateral index + 1
        command = np.asarray(clip["gt_command"], dtype=np.int64)
        valid = (command >= 1) & (command <= len(LATERAL_MIRROR))
        out["gt_command"] = np.where(valid, mirror_lateral(np.where(valid, command - 1, -1)) + 1, command)
    if "instruction" in clip:
        out["instruction"] = mirror_instruction(str(clip["instruction"]))
    if clip.get("lidar") is not None:
        out["lidar"] = [_negate_y(points) for points in clip["lidar"]]
    if clip.get("actors") is not None:
        out["actors"] = [_mirror_actors(boxes) for boxes in clip["actors"]]
    for key in [k for k in clip if k.startswith("rgb_")]:
        view = key[len("rgb_"):]
        # uint8 [T, H, W, 3]: flip the width axis.
        out[f"rgb_{_VIEW_SWAP.get(view, view)}"] = np.ascontiguousarray(np.asarray(clip[key])[:, :, ::-1])
    if "vision_tokens" in clip:
        if MIRRORED_TOKENS not in clip:
            raise ConfigError("data.features.augment.mirror_probability > 0 on a feature cache built without mirrored "
                              "tokens: rebuild it (`lad-data cache-features` with the same setting)")
        out["vision_tokens"], out[MIRRORED_TOKENS] = clip[MIRRORED_TOKENS], clip["vision_tokens"]
    return out
