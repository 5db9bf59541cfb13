"""Load the agent configuration (``conf/agent``): ``default.yaml`` plus an optional delta file and overrides."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf

from lad_drive.config import load_group, merge_checked
from lad_drive.errors import ConfigError

AGENT_SECTIONS: tuple[str, ...] = ("controller", "buffer", "inference", "safety_brake", "kerb_avoidance", "closed_loop", "preprocess",
                                   "expect")


def load_agent_config(name: str = "default", overrides: Sequence[str] | None = None) -> DictConfig:
    """``conf/agent/default.yaml``, merged with ``conf/agent/<name>.yaml`` and dotlist ``overrides``, on the typed
    schema (lad_drive/schemas/agent.py: a misspelt key or a wrong type is a ConfigError naming it)."""
    return load_group("agent", name, overrides)


def as_agent_config(cfg: Any) -> DictConfig:
    """Accept the agent tree itself, a full config with an ``agent`` key, a plain dict, or None (defaults).

    The given tree is merged over ``conf/agent/default.yaml``, so callers (experiments, the pipeline) pass only
    what they change, e.g. ``{"controller": {"turn_pid": {"k_p": 1.25}}}``.
    """
    if cfg is None:
        return load_agent_config()
    if not isinstance(cfg, DictConfig):
        cfg = OmegaConf.create(cfg)
    if "agent" in cfg and "controller" not in cfg:
        return as_agent_config(cfg.agent)  # a full config: its agent section (null where it changes nothing)
    unknown = sorted(set(cfg.keys()) - set(AGENT_SECTIONS) - {"carla"})
    if unknown:
        raise ConfigError(f"agent config: unknown section(s) {unknown}; known: {list(AGENT_SECTIONS)}")
    return merge_checked("agent", load_agent_config(), cfg)
