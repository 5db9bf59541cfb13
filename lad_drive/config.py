"""Hydra/OmegaConf helpers: where `conf/` lives, custom resolvers, composing configs from code.

Import this module before composing a config (the CLIs and the tests do) so the resolvers exist.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

# `conf/` sits at the repository root next to the packages (editable install). LAD_CONFIG_DIR overrides.
CONF_DIR = Path(os.environ.get("LAD_CONFIG_DIR", Path(__file__).resolve().parents[1] / "conf"))


def wandb_offline() -> bool:
    """wandb runs offline unless the user configured it to go online (API key or WANDB_MODE=online)."""
    mode = os.environ.get("WANDB_MODE", "").lower()
    if mode in ("offline", "disabled", "dryrun"):
        return True
    if mode == "online":
        return False
    return not os.environ.get("WANDB_API_KEY")


# CPU flags of native bf16 arithmetic (Intel AMX, AVX512-BF16): without them bf16 autocast is emulated and several
# times *slower* than float32 (measured 6x on a 2-core Xeon with AVX512 only, small GEMMs). With AVX512-BF16 (Zen 4)
# a `tiny` step is as fast as float32 once oneDNN's kernel cache holds the run's shapes (`onednn_primitive_cache`),
# and float32 training there drove worse on both seeds tried (docs/results.md §21, benchmarks/train_step.py).
NATIVE_BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_precision(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """Lightning precision for CPU training: ``bf16-mixed`` where the CPU does bf16 natively, else ``32-true``."""
    try:
        flags = set(Path(cpuinfo).read_text(errors="replace").split())
    except OSError:
        return "32-true"
    return "bf16-mixed" if flags & set(NATIVE_BF16_CPU_FLAGS) else "32-true"


def shard_urls(shards_dir: str, split: str, count: int | None) -> str:
    """The ``split`` shards of a pack folder: a brace pattern of a fixed ``count`` (``train-{000000..000003}.tar``,
    the names `lad-data pack` writes), or every shard of the split (``train-*.tar``) when the count is null, so the
    shard counts are written once, in the pack config, and the data config derives its URLs from them."""
    if count is None:
        return f"{shards_dir}/{split}-*.tar"
    return f"{shards_dir}/{split}-{{000000..{int(count) - 1:06d}}}.tar"


def _register_resolvers() -> None:
    if not OmegaConf.has_resolver("lad_wandb_offline"):
        OmegaConf.register_new_resolver("lad_wandb_offline", wandb_offline)
    if not OmegaConf.has_resolver("lad_cpu_precision"):
        OmegaConf.register_new_resolver("lad_cpu_precision", cpu_precision)
    if not OmegaConf.has_resolver("lad_shard_urls"):
        OmegaConf.register_new_resolver("lad_shard_urls", shard_urls)


_register_resolvers()


def select(cfg: Any, dotted: str, default: Any = None) -> Any:
    """``cfg["a"]["b"]`` for ``"a.b"`` on dicts, OmegaConf nodes or attribute objects (a config read back from a
    checkpoint is a plain dict); ``default`` when any level is missing, the stored value (even None) otherwise."""
    node = cfg
    for part in dotted.split("."):
        if node is None:
            return default
        if isinstance(node, Mapping) or hasattr(node, "get"):
            try:
                if part not in node:
                    return default
                node = node.get(part)
            except Exception:  # OmegaConf structured nodes raise on unknown keys
                return default
        elif hasattr(node, part):
            node = getattr(node, part)
        else:
            return default
    return node


def one_line(exc: BaseException) -> str:
    """An OmegaConf/Hydra error as one line: its first line and, where it names one, the key."""
    key = getattr(exc, "full_key", None)
    return f"{str(exc).splitlines()[0]}{f' (key {key})' if key else ''}"


def compose(overrides: list[str] | None = None, config_name: str = "train") -> DictConfig:
    """Compose a config from ``conf/`` outside of a Hydra app (tests, notebooks, benchmarks), checked against the
    schemas like ``lad-train``'s: a wrong type, an unknown key or an unknown option is a one-line ConfigError."""
    cfg = _hydra_compose(config_name, overrides)
    check_schema_keys(cfg)
    return cfg


def _hydra_compose(config_name: str | None, overrides, what: str | None = None) -> DictConfig:
    """Hydra's compose of ``conf/`` with the schemas registered. Inside a running Hydra app (``lad-train``, whose
    search path is ``conf/`` too) it composes with that app's Hydra, which allows one context at a time; elsewhere
    it opens its own. A composition error is a one-line ConfigError (naming ``what`` when given)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException

    from lad_drive import schemas
    from lad_drive.errors import ConfigError

    schemas.register()  # conf/ files name their schema in their defaults list: it must be in the store first
    try:
        if GlobalHydra.instance().is_initialized():
            return hydra_compose(config_name=config_name, overrides=list(overrides or []))
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return hydra_compose(config_name=config_name, overrides=list(overrides or []))
    except HydraException as exc:
        raise ConfigError(f"{what + ' config: ' if what else ''}{one_line(exc.__cause__ or exc)}") from exc


def unknown_keys(node: DictConfig, prefix: str = "") -> list[str]:
    """Dotted keys under a schema-typed section that its dataclass does not declare. Hydra's ``+key=value``
    appends with ``force_add`` and so bypasses the schema; ``dict[str, Any]`` fields and untyped sections hold any
    key."""
    schema = OmegaConf.get_type(node)
    fields = {f.name for f in dataclasses.fields(schema)} if dataclasses.is_dataclass(schema) else None
    found = []
    for key in node.keys():
        if fields is not None and key not in fields:
            found.append(f"{prefix}{key}")
        elif not (OmegaConf.is_missing(node, key) or OmegaConf.is_interpolation(node, key)) and isinstance(
                child := node[key], DictConfig):  # no interpolation resolved: paths may not be set yet
            found += unknown_keys(child, f"{prefix}{key}.")
    return found


def check_schema_keys(cfg: DictConfig) -> None:
    """A ConfigError naming every key an override added where a schema types the section (``+pretrain.lane_points=5``,
    a target taken out, would otherwise be added silently and read by nothing)."""
    from lad_drive.errors import ConfigError

    if found := unknown_keys(cfg):
        raise ConfigError(f"unknown config keys {found}: not in their schema (lad_drive/schemas/)")


def _is_user_file(entry: str) -> bool:
    """A YAML path of the user's (a ``.yaml``/``.yml`` name or a path), not the name of a file in a conf/ group."""
    return Path(entry).suffix in (".yaml", ".yml") or os.sep in entry


def merge_dotlist(cfg: DictConfig, overrides, what: str) -> DictConfig:
    """``cfg`` with overrides merged in: a dotlist (``["a.b=1"]``) or a nested mapping (its None values skipped at
    the top level: unset CLI options). A malformed override is a ConfigError naming ``what``."""
    from lad_drive.errors import ConfigError

    if not overrides:
        return cfg
    try:
        if isinstance(overrides, Mapping):
            delta = OmegaConf.create({k: v for k, v in overrides.items() if v is not None})
        else:
            delta = OmegaConf.from_dotlist(list(overrides))
        return OmegaConf.merge(cfg, delta)
    except Exception as exc:  # OmegaConf raises several types for malformed overrides
        raise ConfigError(f"bad {what} override in {overrides}: {one_line(exc)}") from exc


def load_group(group: str, name_or_path: str | Path | None = "default", overrides=None, *,
               base: str | None = "default", what: str | None = None) -> DictConfig:
    """The one loader of a ``conf/<group>/`` config outside ``lad-train``'s own tree (agent, sim, pack, labeling,
    anchors, reproduce, ...): Hydra composes ``<base>.yaml`` then ``name_or_path`` (``+group@_global_=[base,name]``:
    a file of the group is a delta that states only what it changes, lists replaced whole); a YAML path of the
    user's is merged on top the same way; ``overrides`` (see :func:`merge_dotlist`) last. ``base=None`` loads the
    named file alone. Groups with a schema in Hydra's ConfigStore (agent, sim, reproduce: ``defaults: [schema,
    _self_]``) come out typed, and a user's file merged onto them is checked against it.

    Every problem is a one-line ConfigError naming ``what`` (default: the group) and, for an unknown name, the
    files the group holds.
    """
    from lad_drive.errors import ConfigError

    what = what or group
    folder = CONF_DIR / group
    name = str(name_or_path or base or "default")

    def check(entry: str) -> str:
        if not (folder / f"{entry}.yaml").is_file():
            if entry == base or not folder.is_dir():
                raise ConfigError(f"{what} config {folder / entry}.yaml is missing (set LAD_CONFIG_DIR to a full "
                                  "conf/ tree)")
            known = sorted(p.stem for p in folder.glob("*.yaml"))
            raise ConfigError(f"{what} config {entry!r} not found (conf/{group}/ holds {known})")
        return entry

    user_file = Path(name) if _is_user_file(name) else None
    if user_file is not None and not user_file.is_file():
        raise ConfigError(f"{what} config {user_file} does not exist")
    entries = [check(e) for e in dict.fromkeys(([base] if base is not None else []) + ([] if user_file else [name]))]
    cfg = copy.deepcopy(_composed_group(group, tuple(entries), what)) if entries else OmegaConf.create({})
    if user_file is not None:
        cfg = merge_checked(what, cfg, OmegaConf.load(user_file))
    return merge_dotlist(cfg, overrides, what)


@functools.lru_cache(maxsize=64)
def _composed_group(group: str, entries: tuple[str, ...], what: str) -> DictConfig:
    """``conf/<group>/`` files composed by Hydra, typed by their schema where they extend one; cached (a world is
    built per route from the default tree, and composing costs ~0.2 s), so callers get a copy."""
    # composed at the root (@_global_): an error names the key as the group's files spell it
    cfg = _hydra_compose(None, [f"+{group}@_global_=[{','.join(entries)}]"], what)
    OmegaConf.set_struct(cfg, None)  # unset Hydra's flag: the schema merged on below closes what it types
    if dataclasses.is_dataclass(schema := OmegaConf.get_type(cfg)):
        cfg = merge_onto_schema(schema, cfg, what)  # OmegaConf's flags: dataclass sections closed, dict fields open
    return cfg


def merge_onto_schema(schema: type, cfg, what: str) -> DictConfig:
    """``cfg`` merged onto the structured config ``schema``: unknown keys and wrong types are a ConfigError.
    Sections typed by frozen dataclasses (the pack's clips, cameras, labeling) are made writable first: OmegaConf
    makes them read-only, and nothing could be merged onto them."""
    base = OmegaConf.structured(schema)
    _writable(base)
    return merge_checked(what, base, cfg)


def _writable(node) -> None:
    OmegaConf.set_readonly(node, None)
    for key in node.keys() if isinstance(node, DictConfig) else range(len(node)):
        if not OmegaConf.is_missing(node, key) and OmegaConf.is_config(child := node[key]):
            _writable(child)


def merge_checked(what: str, *configs) -> DictConfig:
    """``OmegaConf.merge(*configs)``; onto a schema-backed config an unknown key or a wrong type is a one-line
    ConfigError naming ``what`` and the key."""
    from omegaconf.errors import OmegaConfBaseException

    from lad_drive.errors import ConfigError

    try:
        return OmegaConf.merge(*configs)
    except OmegaConfBaseException as exc:
        raise ConfigError(f"{what} config: {one_line(exc)}") from None


def typed(schema: type, cfg, what: str):
    """The dataclass ``schema`` built from a config mapping (None: its defaults) through OmegaConf's structured
    configs, the one config system: missing keys keep the dataclass's defaults, an unknown key or a value of the
    wrong type is a one-line ConfigError naming ``what`` and the key. A DictConfig is resolved to plain values
    first: a section already typed by another schema (the agent config's ``safety_brake`` by its fields' dataclass)
    would otherwise keep that type through the merge and build the other class."""
    if OmegaConf.is_config(cfg):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    return _tuples(OmegaConf.to_object(merge_onto_schema(schema, cfg or {}, what)))


def _tuples(built):
    """``built`` with tuple-typed fields as tuples again (OmegaConf returns lists), in nested dataclasses too:
    frozen dataclasses stay hashable and compare equal to their defaults."""
    import typing

    hints = typing.get_type_hints(type(built))
    changes = {}
    for f in dataclasses.fields(built):
        value = getattr(built, f.name)
        if dataclasses.is_dataclass(value):
            changes[f.name] = _tuples(value)
        elif isinstance(value, list) and tuple in (typing.get_origin(hints[f.name]),
                                                   *map(typing.get_origin, typing.get_args(hints[f.name]))):
            changes[f.name] = tuple(value)
    return dataclasses.replace(built, **changes) if changes else built


def experiment_names() -> list[str]:
    """Every experiment defined in ``conf/experiment/`` (one YAML per experiment)."""
    return sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
