"""Every config's typed shape, one dataclass tree per ``conf/`` group, and the one place they enter Hydra's
ConfigStore.

The schemas sit on the config floor (docs/architecture.md): plain dataclasses that import nothing of the project,
so the composers (``lad_drive.config.compose``, ``lad-train``) can register them before any package that reads a
config is imported.
``conf/`` files name their schema first in their defaults list (``defaults: [schema, _self_]``, Hydra's
"extending a schema" pattern), so composing ``lad-train``'s tree checks every key and type of the ``data`` and
``model`` groups and of ``conf/train.yaml``'s own sections: a misspelt key or ``optim.lr=fast`` fails at compose
time, naming the key. The groups ``lad-train``'s tree does not hold (agent, sim, reproduce) extend theirs the same
way and are composed by :func:`lad_drive.config.load_group`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from omegaconf import MISSING

from lad_drive.schemas.agent import AgentConfig
from lad_drive.schemas.data import DataConfig
from lad_drive.schemas.model import LMDriveVisionEncoder, ModelConfig, SmallVisionEncoder
from lad_drive.schemas.reproduce import StudyConfig
from lad_drive.schemas.sim import SimConfig
from lad_drive.schemas.training import OnPolicyConfig, Optim, PretrainConfig


@dataclass
class TrainConfig:
    """``conf/train.yaml``: its own sections typed; the groups (``data``, ``model``) carry their own schemas, the
    Lightning ones (``trainer``, ``logger``, ``callbacks``) are ``_target_`` trees Hydra instantiates."""

    paths: Any = MISSING
    data: Any = MISSING
    model: Any = MISSING
    trainer: Any = MISSING
    logger: Any = MISSING
    callbacks: Any = MISSING
    experiment_name: str = MISSING
    run_name: str = MISSING
    seed: int = MISSING
    cpu_threads: int | None = MISSING
    onednn_primitive_cache: int | None = MISSING
    pipeline: Any = MISSING
    training: Any = MISSING
    pretrain: PretrainConfig = MISSING
    on_policy: OnPolicyConfig = MISSING
    optim: Optim = MISSING
    ckpt_path: str | None = MISSING
    agent: Any = None  # an experiment's changes to conf/agent (the closed loop merges them onto it)


# (group, name, node): ``conf/<group>/*.yaml`` list ``name`` first in their defaults; group None is the primary.
SCHEMAS = (
    (None, "train_schema", TrainConfig),
    ("data", "schema", DataConfig),
    ("model", "schema", ModelConfig),
    ("model/vision_encoder", "small_schema", SmallVisionEncoder),
    ("model/vision_encoder", "lmdrive_schema", LMDriveVisionEncoder),
    ("agent", "schema", AgentConfig),
    ("sim", "schema", SimConfig),
    ("reproduce", "schema", StudyConfig),
)


@functools.cache
def register() -> None:
    """Put :data:`SCHEMAS` into Hydra's ConfigStore, once per process. Called where a config is composed
    (``lad_drive.config.compose``, ``lad-train``), not on import: processes that only load a group (a closed-loop
    worker, ``lad-eval``) need not import Hydra's store."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    for group, name, node in SCHEMAS:
        store.store(group=group, name=name, node=node)
