"""Config contracts: every experiment composes, paths are relative/env-driven, run dirs are keyed on a name."""

from __future__ import annotations

import os
import re
from types import SimpleNamespace

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from lad_drive.config import CONF_DIR, compose, cpu_precision, experiment_names, select
from lad_drive.errors import ConfigError

EXPERIMENTS = experiment_names()


def test_experiments_exist():
    assert {"tiny", "paper"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes_and_resolves(experiment, lad_env):
    cfg = compose([f"experiment={experiment}"])
    # Everything resolves (no missing interpolations) except user-supplied paper-scale paths, which may be null.
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["experiment_name"] == experiment
    assert resolved["paths"]["run_dir"].startswith(str(lad_env / "outputs"))
    for key in ("data", "model", "trainer", "logger", "callbacks"):
        assert key in resolved
    # composed onto the schemas (lad_drive/schemas/): every key they declare has a value, none is left ``???``
    assert "???" not in OmegaConf.to_yaml(cfg)
    assert OmegaConf.get_type(cfg.model).__name__ == "ModelConfig" and OmegaConf.get_type(cfg.data).__name__ == "DataConfig"


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_trainer_loggers_callbacks_instantiate(experiment, lad_env):
    # Instantiate at CPU size: the trainer group of every experiment must be constructible here.
    cfg = compose([f"experiment={experiment}", "trainer=cpu", "trainer.max_epochs=1"])
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    loggers = [instantiate(c) for c in cfg.logger.values()]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    assert trainer.max_epochs == 1
    assert len(callbacks) >= 1


@pytest.mark.parametrize("trainer", ["cpu", "gpu", "ddp", "fsdp", "slurm"])
def test_trainer_group_composes(trainer, lad_env):
    cfg = compose(["experiment=tiny", f"trainer={trainer}"])
    assert cfg.trainer._target_ == "lightning.pytorch.Trainer"


def test_run_dir_is_keyed_on_run_name_not_time(lad_env, monkeypatch):
    monkeypatch.setenv("LAD_RUN_NAME", "job-1234")
    cfg = compose(["experiment=tiny"])
    assert cfg.paths.run_dir.endswith("job-1234")
    text = "\n".join(p.read_text() for p in CONF_DIR.rglob("*.yaml"))
    assert "${now:" not in text, "timestamped run dirs multiply under DDP"


def test_no_absolute_paths_in_configs():
    pattern = re.compile(r"(^|[\s:'\"])/(home|data|mnt|scratch|users|root|opt|tmp|work)/")
    offenders = [str(p) for p in CONF_DIR.rglob("*.yaml") if pattern.search(p.read_text())]
    assert not offenders, f"absolute paths in {offenders}"


def test_wandb_offline_without_api_key(lad_env, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    cfg = compose(["experiment=tiny"])
    assert cfg.logger.wandb.offline is True
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    assert compose(["experiment=tiny"]).logger.wandb.offline is False


@pytest.mark.parametrize("flags, precision", [
    ("fpu avx512f amx_bf16 amx_tile avx512_bf16", "bf16-mixed"),  # Sapphire Rapids: the AMX matrix unit
    ("fpu avx512f avx512_bf16", "bf16-mixed"),  # Zen 4: float32 trained as fast but drove worse (§21)
    ("fpu avx2 avx512f", "32-true"),  # bf16 emulated
])
def test_cpu_training_precision_is_bf16_only_where_the_cpu_does_bf16_natively(tmp_path, flags, precision):
    """``trainer.precision`` on a CPU (``lad_cpu_precision``): measured per machine, docs/results.md §21."""
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
    assert cpu_precision(cpuinfo) == precision
    assert cpu_precision(tmp_path / "missing") == "32-true"


def test_typed_builds_a_dataclass_through_the_structured_config_and_names_the_section():
    from dataclasses import dataclass

    from lad_drive.config import typed

    @dataclass(frozen=True)
    class Knobs:
        size: tuple[int, int] = (4, 3)
        rate: float = 1.0
        limit: int | None = None
        strict: bool = True

    assert typed(Knobs, None, "knobs") == Knobs()
    got = typed(Knobs, {"size": ["8", 6], "rate": 2, "limit": None}, "knobs")
    assert got == Knobs(size=(8, 6), rate=2.0, limit=None) and isinstance(got.rate, float)
    assert hash(got) == hash(Knobs(size=(8, 6), rate=2.0))  # tuples again: a frozen config stays hashable
    with pytest.raises(ConfigError, match=r"knobs config: Key 'sise' not in 'Knobs' \(key sise\)"):
        typed(Knobs, {"sise": [1, 2]}, "knobs")
    with pytest.raises(ConfigError, match=r"knobs config: .*'maybe'.* \(key strict\)"):
        typed(Knobs, {"strict": "maybe"}, "knobs")
    with pytest.raises(ConfigError, match=r"knobs config: .*'fast'.* \(key rate\)"):
        typed(Knobs, {"rate": "fast"}, "knobs")


def test_typed_builds_its_own_class_from_a_section_another_schema_typed():
    """A composed config's section is typed by the schema's dataclass; a class that extends it with behaviour (the
    agent's SafetyBrake over SafetyBrakeConfig) is still what ``typed`` builds, from the section's values."""
    from dataclasses import dataclass

    from omegaconf import OmegaConf

    from lad_drive.config import typed

    @dataclass
    class Fields:
        rate: float = 1.0
        ratio: float = 0.5

    @dataclass
    class Behaviour(Fields):
        def doubled(self) -> float:
            return 2 * self.rate

    section = OmegaConf.merge(OmegaConf.structured(Fields), {"rate": 3, "ratio": "${.rate}"})
    built = typed(Behaviour, section, "behaviour")
    assert type(built) is Behaviour and built.doubled() == 6.0 and built.ratio == 3.0


def test_select_reads_dotted_keys_from_dicts_omegaconf_and_objects():
    """One lookup for configs however they arrive: composed (OmegaConf), read back from a checkpoint (dict)."""
    plain = {"data": {"features": {"max_frames": 16, "seed": None}}}
    for cfg in (plain, OmegaConf.create(plain), SimpleNamespace(data=SimpleNamespace(**plain["data"]))):
        assert select(cfg, "data.features.max_frames") == 16
        assert select(cfg, "data.features.seed", default=3) is None  # stored None is a value, not a miss
        assert select(cfg, "data.features.missing", default=3) == 3
        assert select(cfg, "data.nothing.here") is None
    assert select(None, "a.b", default=1) == 1
    structured = OmegaConf.create(plain)
    OmegaConf.set_struct(structured, True)
    assert select(structured, "data.unknown", default="d") == "d"


def test_load_group_is_a_base_plus_a_delta_plus_overrides(tmp_path):
    """``conf/<group>/default.yaml``, then the named file's changes, then overrides (a dotlist or a mapping whose
    None values are unset CLI options); an unknown name lists the group's files; a YAML path is a user's delta."""
    from lad_drive.config import load_group

    base = load_group("pack")
    embedded = load_group("pack", "embedded")
    assert set(base) <= set(embedded) and embedded.jpeg_quality == 85  # a delta: default's keys are all there
    assert load_group("pack", "embedded", ["jpeg_quality=70"]).jpeg_quality == 70
    assert load_group("pack", "embedded", {"jpeg_quality": None}).jpeg_quality == 85
    user = tmp_path / "mine.yaml"
    user.write_text("jpeg_quality: 60\n")
    assert load_group("pack", str(user)).jpeg_quality == 60 and set(base) <= set(load_group("pack", str(user)))
    assert set(load_group("pack", str(user), base=None)) == {"jpeg_quality"}
    with pytest.raises(ConfigError, match=r"pack config 'nope' not found \(conf/pack/ holds \['default', 'embedded'\]\)"):
        load_group("pack", "nope")
    with pytest.raises(ConfigError, match="does not exist"):
        load_group("pack", str(tmp_path / "missing.yaml"))
    with pytest.raises(ConfigError, match="bad study override"):
        load_group("reproduce", overrides=["seeds=[1"], what="study")


def test_every_group_is_composed_by_hydra_typed_by_its_schema_also_inside_a_running_hydra_app():
    """load_group composes with Hydra (``+group@_global_=[default,<delta>]``): the agent, sim and study files extend
    their ConfigStore schema (``defaults: [schema, _self_]``), so what comes out is typed. Inside ``lad-train`` (a
    running Hydra app, which allows one context at a time) it composes with that app's Hydra: here a context of
    our own stands in for it."""
    from hydra import initialize_config_dir

    from lad_drive import config
    from lad_drive.agent.config import load_agent_config
    from lad_drive.config import CONF_DIR, load_group
    from lad_drive.reproduce.config import load_study_config
    from lad_drive.schemas.agent import AgentConfig
    from lad_drive.schemas.reproduce import StudyConfig
    from lad_drive.schemas.sim import SimConfig
    from lad_drive.sim.config import load_sim_config

    outside = load_agent_config("carla")
    assert OmegaConf.get_type(outside) is AgentConfig and outside.inference.tick_s == 0.05  # the delta's value
    assert OmegaConf.get_type(load_sim_config()) is SimConfig
    quick = load_study_config("quick")
    assert OmegaConf.get_type(quick) is StudyConfig and dict(quick.closed_loop_routes) == {"tiny": 1}
    assert set(load_study_config("quick", ["closed_loop_routes={short: 2}"]).closed_loop_routes) == {"tiny", "short"}
    sim = OmegaConf.to_container(load_sim_config())
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):  # as lad-train's @hydra.main does
        config._composed_group.cache_clear()  # compose again, now inside the app
        assert OmegaConf.to_container(load_agent_config("carla")) == OmegaConf.to_container(outside)
        assert OmegaConf.to_container(load_sim_config()) == sim
    cached = load_group("pack")
    cached.jpeg_quality = 1  # callers get a copy of the composed (cached) tree
    assert load_group("pack").jpeg_quality != 1


def test_conf_files_are_read_by_the_one_loader():
    """Only lad_drive/config.py opens conf/ YAML files (Hydra composes the rest); a run's resolved_config.yaml is
    an artefact, read where it is used."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    readers = sorted(str(p.relative_to(root)) for package in ("lad_drive", "data_tools")
                     for p in (root / package).rglob("*.py") if "OmegaConf.load(" in p.read_text(encoding="utf-8"))
    assert readers == ["lad_drive/config.py", "lad_drive/reproduce/aggregate.py", "lad_drive/reproduce/driver.py"]


def test_the_agent_config_is_typed_a_misspelt_key_or_a_wrong_type_names_the_key():
    """conf/agent/ is merged onto lad_drive/schemas/agent.py: values keep their types, mistakes fail at load time."""
    from lad_drive.agent.config import as_agent_config, load_agent_config

    cfg = load_agent_config("default", ["controller.steer_scale=0.9"])
    assert cfg.controller.steer_scale == 0.9 and isinstance(cfg.controller.turn_pid.window, int)
    assert load_agent_config("carla").carla.route_planner.max_distance_m == 25.0
    with pytest.raises(ConfigError, match=r"steer_scal.*key controller\.steer_scal\)"):
        load_agent_config("default", ["controller.steer_scal=0.9"])
    with pytest.raises(ConfigError, match=r"could not be converted to Float \(key controller\.steer_scale\)"):
        load_agent_config("default", ["controller.steer_scale=fast"])
    with pytest.raises(ConfigError, match=r"key controller\.turn_pid\.kp"):
        as_agent_config({"controller": {"turn_pid": {"kp": 1.0}}})


def test_the_embedded_default_pins_its_thread_count(monkeypatch, lad_env):
    """Float sums depend on the thread count: experiment=tiny runs at 2 threads on any machine (OMP_NUM_THREADS
    wins when set), and the pipeline applies `cpu_threads` before its first stage."""
    import torch

    from lad_drive.pipeline import run_pipeline

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert compose(["experiment=tiny"]).cpu_threads == 2 and compose([]).cpu_threads is None
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert compose(["experiment=tiny"]).cpu_threads == 1
    before = torch.get_num_threads()
    try:
        run_pipeline(compose(["experiment=tiny", "cpu_threads=3", "pipeline.stages=[config]"]))
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_the_pipeline_sizes_onednns_kernel_cache_unless_the_environment_does(monkeypatch, lad_env):
    """bf16 autocast compiles a oneDNN kernel per GEMM shape; the pipeline raises the cache above oneDNN's 1024
    (same kernels, same numbers: docs/results.md §21) before its first stage, and a user's variable wins."""
    from lad_drive.pipeline import ONEDNN_CACHE_VARIABLE, run_pipeline

    monkeypatch.delenv(ONEDNN_CACHE_VARIABLE, raising=False)
    run_pipeline(compose(["experiment=tiny", "pipeline.stages=[config]"]))
    assert os.environ[ONEDNN_CACHE_VARIABLE] == str(compose([]).onednn_primitive_cache) and int(
        os.environ[ONEDNN_CACHE_VARIABLE]) > 1024
    monkeypatch.setenv(ONEDNN_CACHE_VARIABLE, "2048")
    run_pipeline(compose(["experiment=tiny", "onednn_primitive_cache=4096", "pipeline.stages=[config]"]))
    assert os.environ[ONEDNN_CACHE_VARIABLE] == "2048"


def test_the_data_section_is_typed_a_wrong_type_or_an_added_key_names_the_key(lad_env):
    """conf/data files extend lad_drive/schemas/data.py (``defaults: [schema, ...]``): composing checks every
    type, and a key that ``+data...=`` adds (Hydra's ``+`` bypasses the schema) is named too."""
    with pytest.raises(ConfigError, match=r"could not be converted to Integer \(key data.batch_size\)"):
        compose(["experiment=tiny", "data.batch_size=four"])
    with pytest.raises(ConfigError, match="data.features.augment.yaw_probability"):
        compose(["experiment=tiny", "+data.features.augment.yaw_probability=0.5"])


def test_the_model_section_is_typed_with_one_schema_per_vision_encoder(lad_env):
    """The same for ``model`` (lad_drive/schemas/model.py): every model file (tiny, smol, paper) and every
    experiment's changes fit it (test_experiment_composes_and_resolves), a wrong type does not. The vision
    encoder is a subgroup (conf/model/vision_encoder/{small,lmdrive}.yaml), each kind typed by its own dataclass:
    a composed config carries exactly its encoder's keys, and one kind's key on the other is an error."""
    with pytest.raises(ConfigError, match=r"could not be converted to Integer \(key model.diffusion.d_model\)"):
        compose(["experiment=tiny", "model.diffusion.d_model=big"])
    tiny, paper = compose(["model=tiny"]).model.vision_encoder, compose(["model=paper"]).model.vision_encoder
    assert (tiny.kind, paper.kind) == ("small", "lmdrive")
    assert "camera_grids" in tiny and "rgb_backbone" not in tiny and "stages" not in tiny.lidar
    assert "rgb_backbone" in paper and "camera_grids" not in paper and "stages" in paper.lidar
    assert compose(["model/vision_encoder=lmdrive"]).model.vision_encoder.kind == "lmdrive"
    with pytest.raises(ConfigError, match="rgb_backbone"):
        compose(["model=tiny", "model.vision_encoder.rgb_backbone=resnet50d"])


def test_the_pretrain_on_policy_and_optim_sections_are_typed_a_stale_key_is_named(lad_env):
    """conf/train.yaml extends lad_drive/schemas TrainConfig, whose ``pretrain``, ``on_policy`` and ``optim`` are
    typed: ``+pretrain.lane_points=5`` — a target taken out — would otherwise be added silently and read by
    nothing. ``lad-train`` runs the same key check at its config stage."""
    with pytest.raises(ConfigError, match="pretrain.lane_points"):
        compose(["experiment=tiny", "+pretrain.lane_points=5"])
    with pytest.raises(ConfigError, match=r"\(key pretrain.epochs\)"):
        compose(["experiment=tiny", "pretrain.epochs=two"])
    with pytest.raises(ConfigError, match=r"\(key on_policy.rounds\)"):
        compose(["experiment=tiny", "on_policy.rounds=two"])
    with pytest.raises(ConfigError, match=r"\(key optim.lr\)"):
        compose(["experiment=tiny", "optim.lr=fast"])
