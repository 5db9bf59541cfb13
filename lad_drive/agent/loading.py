"""Build a :class:`LADDriveAgent` from a checkpoint (or a model) and check that the two belong together.

A checkpoint carries its resolved training config; the agent reuses its feature settings (image sizes, LiDAR
points, instruction length) and its pack-time camera sizes, and refuses combinations the model never saw in
training (a longer history, another frame spacing or waypoint spacing, another model than expected).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from lad_drive.agent.agent import LADDriveAgent
from lad_drive.agent.config import as_agent_config
from lad_drive.agent.preprocess import (
    CAMERA_SIZE_KEYS,
    ObservationPreprocessor,
    resolve_camera_sizes,
    resolve_ego_half_extent,
)
from lad_drive.config import select
from lad_drive.constants import (
    CLIP_FRAME_INTERVAL,
    MAX_CLIP_FRAMES,
    NUM_WAYPOINTS,
    SOURCE_FRAME_RATE_HZ,
    WAYPOINT_DT_S,
)
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.data.shards import ShardManifest
from lad_drive.errors import ConfigError

TRAINING_FRAME_INTERVAL_S = CLIP_FRAME_INTERVAL / SOURCE_FRAME_RATE_HZ
# Relative tolerance when comparing spacings written as decimals in YAML.
_SPACING_RTOL = 1e-6


def load_checkpoint(path: str | Path) -> tuple[torch.nn.Module, Any]:
    """(model, resolved training config) from a Lightning checkpoint of ``lad-train``."""
    from lad_drive.models.trained import checkpoint_run_config, load_model_from_checkpoint

    model, hparams = load_model_from_checkpoint(path)
    return model, checkpoint_run_config(hparams)


def _pack_config_from_manifest(run_cfg: Any) -> dict | None:
    """The pack config (camera sizes, LiDAR ego box) recorded in the training shards' ``manifest.json``, if any."""
    shards_dir = select(run_cfg, "data.shards_dir")
    if not shards_dir:
        return None
    try:
        return ShardManifest.load(str(shards_dir)).config
    except ConfigError:
        return None


def trained_window(run_cfg: Any) -> int | None:
    """Clip length (frames) the checkpoint was trained on, if its config records it."""
    features = select(run_cfg, "data.features") or {}
    frames = select(features, "max_frames") or select(run_cfg, "data.max_frames")
    return None if frames is None else int(frames)


def check_compatibility(agent_cfg: Any, run_cfg: Any, model: torch.nn.Module | None = None) -> None:
    """Raise :class:`ConfigError` when the agent config does not fit the checkpoint's training setup."""
    trained_frames = trained_window(run_cfg)
    if trained_frames is not None and int(agent_cfg.buffer.max_frames) > int(trained_frames):
        raise ConfigError(
            f"agent.buffer.max_frames={agent_cfg.buffer.max_frames} exceeds the checkpoint's data.max_frames="
            f"{trained_frames}"
        )
    interval = float(agent_cfg.buffer.frame_interval_s)
    if abs(interval - TRAINING_FRAME_INTERVAL_S) > _SPACING_RTOL * TRAINING_FRAME_INTERVAL_S:
        raise ConfigError(
            f"agent.buffer.frame_interval_s={interval} differs from the training clips' {TRAINING_FRAME_INTERVAL_S} s"
        )
    dt = float(agent_cfg.controller.waypoint_dt_s)
    if abs(dt - WAYPOINT_DT_S) > _SPACING_RTOL * WAYPOINT_DT_S:
        raise ConfigError(f"agent.controller.waypoint_dt_s={dt} differs from the trained waypoint spacing {WAYPOINT_DT_S}")
    expected = agent_cfg.expect.model_name
    trained_name = select(run_cfg, "model.name")
    if expected is not None and trained_name is not None and str(expected) != str(trained_name):
        raise ConfigError(f"agent.expect.model_name={expected!r} but the checkpoint holds {trained_name!r}")
    indices = list(agent_cfg.controller.aim_waypoints) + list(agent_cfg.controller.speed_waypoints)
    if any(not 0 <= int(i) < NUM_WAYPOINTS for i in indices):
        raise ConfigError(f"agent.controller waypoint indices {indices} must lie in 0..{NUM_WAYPOINTS - 1}")


def build_agent(source: str | Path | torch.nn.Module, agent_cfg: Any = None, run_cfg: Any = None) -> LADDriveAgent:
    """The driving agent for a checkpoint path or an in-memory model (``run_cfg`` = its training config)."""
    agent_cfg = as_agent_config(agent_cfg)
    if isinstance(source, torch.nn.Module):
        model = source
        run_cfg = OmegaConf.create(run_cfg or {}) if not OmegaConf.is_config(run_cfg) else run_cfg
    else:
        model, run_cfg = load_checkpoint(source)
    if agent_cfg.buffer.max_frames is None:  # null: the history the model was trained on
        agent_cfg.buffer.max_frames = trained_window(run_cfg) or MAX_CLIP_FRAMES
    check_compatibility(agent_cfg, run_cfg, model)
    if select(agent_cfg, "preprocess.cameras") is None and not any(select(run_cfg, k) for k in CAMERA_SIZE_KEYS):
        pack = _pack_config_from_manifest(run_cfg)
        if pack is not None:
            recorded = {key: pack[key] for key in ("cameras", "lidar") if isinstance(pack.get(key), dict)}
            run_cfg = OmegaConf.merge(run_cfg, {"data": {"pack": recorded}})
    features_cfg = select(run_cfg, "data.features")
    features_cfg = OmegaConf.to_container(features_cfg, resolve=True) if OmegaConf.is_config(features_cfg) else {}
    tokenizer = getattr(model, "tokenizer", None)
    if tokenizer is None:
        raise ConfigError("the model has no tokenizer (model.tokenizer); it cannot read instructions")
    builder = ClipFeatureBuilder(features_cfg, tokenizer=tokenizer, train=False)
    preprocessor = ObservationPreprocessor(
        resolve_camera_sizes(agent_cfg, run_cfg), resolve_ego_half_extent(agent_cfg, run_cfg), builder.use_lidar
    )
    return LADDriveAgent(model, builder, preprocessor, agent_cfg)
