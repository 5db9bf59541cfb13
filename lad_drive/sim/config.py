"""Load the embedded-world configuration (``conf/sim``): the tree ``sim=default`` composes."""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf

from lad_drive.config import load_group, merge_onto_schema
from lad_drive.errors import ConfigError

SIM_PARTS: tuple[str, ...] = ("world", "sensors", "expert", "suites", "recorder")


def load_sim_config(overrides: Sequence[str] | None = None) -> DictConfig:
    """``{world, sensors, expert, suites, recorder}`` from ``conf/sim/*.yaml`` with dotlist overrides (``sensors.cameras.width=96``)."""
    return load_group("sim", "default", overrides, what="embedded world")


def typed_sim_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` (the five parts) merged onto the schema (``lad_drive/schemas/sim.py``): an unknown key or a wrong
    type is a ConfigError naming the key; an override merged onto the result is checked the same way."""
    from lad_drive.schemas.sim import SimConfig

    if OmegaConf.get_type(cfg) is SimConfig:  # checked already (a world is built per route: ~50 ms saved each)
        return cfg
    return merge_onto_schema(SimConfig, cfg, "embedded world")


class AttrDict(dict):
    """A plain dict with attribute access: the world reads its config thousands of times per second, and
    OmegaConf node access costs ~20 us each (a tenth of the world's time)."""

    def __getattr__(self, name: str):
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(name) from exc


def plain_config(cfg) -> AttrDict:
    """Resolved, read-only-by-convention copy of a config tree with attribute access."""

    def convert(value):
        if isinstance(value, dict):
            return AttrDict({k: convert(v) for k, v in value.items()})
        if isinstance(value, list):
            return [convert(v) for v in value]
        return value

    container = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg
    return convert(container)


def as_sim_config(cfg: DictConfig | dict | None) -> DictConfig:
    """Accept the sim tree itself, a full config with a ``sim`` key, or None (the defaults)."""
    if cfg is None:
        return load_sim_config()
    if isinstance(cfg, AttrDict):
        return cfg
    if not isinstance(cfg, DictConfig):
        cfg = OmegaConf.create(cfg)
    if "sim" in cfg and "world" not in cfg:
        cfg = cfg.sim
    missing = [p for p in SIM_PARTS if p not in cfg]
    if missing:
        raise ConfigError(f"embedded world config lacks sim.{missing[0]} (compose with sim=default)")
    return typed_sim_config(cfg)
