"""The crossroads family: the same scene instructed left / straight / right, scored for mode averaging.

Routes of the ``crossroads`` suite come in triplets that share the approach, the intersection and the traffic
(``lad_drive.sim.suites``). At a moment where the clips of a scene have full, clearly different expert futures,
those futures are the scene's valid modes; each clip's prediction (made under its own instruction) is classified
by :func:`lad_drive.reproduce.mode_averaging.classify_prediction`.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import torch

from lad_drive.errors import ConfigError
from lad_drive.reproduce.mode_averaging import mode_averaging_rates

ROUTES_MANIFEST = "embedded_routes.json"  # written by `lad-data synth` (lad_drive.sim.collect.MANIFEST)


def route_scenes(routes_dir: str | Path, pattern: str) -> dict[str, tuple[str, str]]:
    """``{route folder name: (scene id, turn letter)}`` from the synth manifest of a crossroads dataset."""
    path = Path(routes_dir) / ROUTES_MANIFEST
    if not path.is_file():
        raise ConfigError(f"{path} not found: build the crossroads routes with `lad-data synth --suite crossroads`")
    regex = re.compile(pattern)
    out: dict[str, tuple[str, str]] = {}
    for route in json.loads(path.read_text())["routes"]:
        match = regex.match(str(route["spec"]["route_id"]))
        if match and route.get("kept", True):
            out[route["name"]] = (f"{match['seed']}_{match['scene']}", match["turn"])
    return out


def scene_cases(clips: Iterable[Mapping], trajectories: Mapping[str, np.ndarray],
                scenes: Mapping[str, tuple[str, str]], frame_tolerance: int = 0,
                min_mode_separation_m: float = 0.0) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """``(prediction, modes, instructed)`` cases from clips (C1 dicts) and per-clip predicted trajectories [T,5,2].

    Clips of the turns of a scene rarely start on the same source frame, so a frame of the scene's first turn is
    matched to the nearest frame of each other turn within ``frame_tolerance`` source frames. A case exists where
    at least two turns have a fully supervised expert future and every pair of their endpoints is at least
    ``min_mode_separation_m`` apart (on the shared approach the futures coincide: nothing to average there).
    """
    per_turn: dict[str, dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]] = defaultdict(lambda: defaultdict(dict))
    for clip in clips:
        if clip["route"] not in scenes or clip["key"] not in trajectories:
            continue
        scene, turn = scenes[clip["route"]]
        traj = np.asarray(trajectories[clip["key"]])
        for t, frame in enumerate(clip["frame_ids"][: len(traj)]):
            if bool(np.asarray(clip["waypoint_mask"][t]).all()):
                per_turn[scene][turn][int(frame)] = (np.asarray(clip["waypoints"][t], dtype=np.float64), traj[t])
    cases = []
    for turns in per_turn.values():
        names = sorted(turns)
        for frame in sorted(turns[names[0]]):
            slot = {names[0]: turns[names[0]][frame]}
            for other in names[1:]:
                near = [f for f in turns[other] if abs(f - frame) <= frame_tolerance]
                if near:
                    slot[other] = turns[other][min(near, key=lambda f: abs(f - frame))]
            if len(slot) < 2:
                continue
            order = sorted(slot)
            modes = np.stack([slot[k][0] for k in order])
            ends = modes[:, -1]
            gaps = np.linalg.norm(ends[:, None] - ends[None], axis=-1)[np.triu_indices(len(order), 1)]
            if gaps.min() < min_mode_separation_m:
                continue
            cases += [(slot[k][1], modes, i) for i, k in enumerate(order)]
    return cases


def clip_windows(clip: Mapping, max_frames: int) -> list[dict]:
    """Cut a clip into consecutive windows of at most ``max_frames`` frames (the model's training length).

    Every per-frame entry (an array or list whose length is the clip's frame count) is sliced; the rest (text,
    ids, notice) is shared. Each window gets its own key (``<key>_w<i>``) and starts with an empty history.
    """
    frames = len(clip["frame_ids"])
    windows = []
    for i, start in enumerate(range(0, frames, max_frames)):
        window = {}
        for key, value in clip.items():
            sliceable = isinstance(value, (list, np.ndarray)) and len(value) == frames
            window[key] = value[start : start + max_frames] if sliceable else value
        window["key"] = f"{clip['key']}_w{i}"
        windows.append(window)
    return windows


@torch.no_grad()
def predict_clips(model, builder, clips: list[Mapping], pad_token_id: int, seed: int,
                  batch_size: int) -> dict[str, np.ndarray]:
    """``{clip key: highest-confidence trajectory [T,5,2]}`` for decoded C1 clips (no shuffling, fixed noise)."""
    from lad_drive.data.collate import collate_clips

    out: dict[str, np.ndarray] = {}
    for start in range(0, len(clips), batch_size):
        chunk = clips[start : start + batch_size]
        batch = collate_clips([builder.sample(c) for c in chunk], pad_token_id)
        generator = torch.Generator().manual_seed(seed + start)
        prediction = model.predict(batch["features"], generator=generator)
        for i, key in enumerate(batch["keys"]):
            frames = int(batch["features"]["frame_mask"][i].sum())
            out[key] = prediction["trajectory"][i, :frames].float().numpy()
    return out


def evaluate_crossroads(ckpt: str | Path, shards: str | list[str], routes_dir: str | Path, mm_cfg, out_path: str | Path,
                        seed: int = 0) -> dict:
    """Mode-averaging rates of one checkpoint on the crossroads shards; writes ``out_path`` (JSON)."""
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.data.reader import read_clips
    from lad_drive.training.checkpoint import load_system

    system = load_system(ckpt)
    run_cfg = system.hparams.get("run_config") or {}
    features_cfg = run_cfg.get("data", {}).get("features")
    if features_cfg is None:
        raise ConfigError(f"{ckpt} carries no data.features config; retrain with lad-train")
    builder = ClipFeatureBuilder(features_cfg, system.tokenizer)
    scenes = route_scenes(routes_dir, str(mm_cfg.route_id_pattern))
    clips = [c for c in read_clips(shards) if c["route"] in scenes]
    if mm_cfg.get("max_scenes") is not None:  # whole scenes only: a lone turn has no other mode to compare with
        kept = sorted({scenes[c["route"]][0] for c in clips})[: int(mm_cfg.max_scenes)]
        clips = [c for c in clips if scenes[c["route"]][0] in kept]
    clips = [w for c in clips for w in clip_windows(c, builder.max_frames)]
    batch = int(run_cfg.get("data", {}).get("batch_size", 4))
    trajectories = predict_clips(system.model, builder, clips, builder.pad_token_id, seed, batch)
    cases = scene_cases(clips, trajectories, scenes, int(mm_cfg.frame_tolerance), float(mm_cfg.min_mode_separation_m))
    result = mode_averaging_rates(cases, float(mm_cfg.far_m), float(mm_cfg.hull_tolerance_m))
    result.update({"checkpoint": str(ckpt), "clips": len(clips), "far_m": float(mm_cfg.far_m),
                   "hull_tolerance_m": float(mm_cfg.hull_tolerance_m)})
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(result, indent=1, allow_nan=True))
    return result
