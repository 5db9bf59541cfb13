"""Checkpoints are checked with ``weights_only=True`` before use, and an unusable one is one line naming the file.

A crafted checkpoint whose unpickling would create a marker file stands for one that runs code: with
``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1`` (torch then unpickles everything it is not explicitly told to restrict)
neither `lad-train ckpt_path=` (:func:`fit`) nor evaluation may let it run. Garbage, empty and truncated files
give `lad-eval openloop` / `closed-loop` one error line (exit code 2) instead of torch's traceback and its advice
to retry with ``weights_only=False``.
"""

from __future__ import annotations

import builtins

import pytest
import torch
from test_training_system import micro_config

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.errors import ConfigError

TORCH_ADVICE = "weights_only"


class _CreatesMarker:
    """Unpickles to ``open(marker, "w")``: the file appears if and only if the pickle was executed."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return builtins.open, (self.marker, "w")


def _crafted(path, marker):
    """A checkpoint with every entry Lightning expects, plus the payload."""
    torch.save({"state_dict": {}, "hyper_parameters": {}, "epoch": 0, "global_step": 0, "optimizer_states": [],
                "loops": {}, "payload": _CreatesMarker(marker)}, path)
    return path


def _truncated(path):
    torch.save({"state_dict": {"w": torch.zeros(64, 64)}, "hyper_parameters": {}}, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


BAD_FILES = {
    "garbage": lambda p: p.write_bytes(b"not a checkpoint at all\x00\xff" * 8) and p,
    "empty": lambda p: p.write_bytes(b"") is not None and p,
    "truncated": _truncated,
}


@pytest.fixture
def unsafe_torch(monkeypatch):
    """torch as a user may have configured it: full unpickling wherever a call does not say weights_only=True."""
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")


def test_resume_refuses_a_crafted_checkpoint_before_lightning_unpickles_it(lad_env, unsafe_torch):
    from lad_drive.training.fit import fit

    marker = lad_env / "pwned"
    evil = _crafted(lad_env / "evil.ckpt", marker)
    cfg = micro_config(lad_env)
    with pytest.raises(Exception) as info:  # noqa: B017 - what matters first is whether the payload ran
        fit(cfg, max_epochs=1, ckpt_path=str(evil))
    assert not marker.exists(), "the crafted pickle ran"
    assert isinstance(info.value, ConfigError), info.value
    message = str(info.value)
    assert "refused" in message and str(evil) in message and "ckpt_path" in message and TORCH_ADVICE not in message


def test_resume_from_a_weights_only_file_names_what_is_missing(lad_env):
    from lad_drive.training.fit import fit

    weights = lad_env / "weights.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}, "hyper_parameters": {}}, weights)
    with pytest.raises(ConfigError, match="optimizer_states") as info:
        fit(micro_config(lad_env), max_epochs=1, ckpt_path=str(weights))
    assert str(weights) in str(info.value) and "\n" not in str(info.value)


def test_loading_a_crafted_checkpoint_for_evaluation_is_refused(tmp_path, unsafe_torch):
    from lad_drive.training.checkpoint import load_system

    marker = tmp_path / "pwned"
    evil = _crafted(tmp_path / "evil.ckpt", marker)
    with pytest.raises(ConfigError, match=r"refused: it pickles [\w.]*open"):
        load_system(evil)
    assert not marker.exists()


@pytest.mark.parametrize("command", ["openloop", "closed-loop"])
@pytest.mark.parametrize("kind", [*BAD_FILES, "crafted"])
def test_eval_commands_report_an_unusable_checkpoint_in_one_line(tmp_path, capsys, unsafe_torch, command, kind):
    marker = tmp_path / "pwned"
    path = tmp_path / f"{kind}.ckpt"
    path = _crafted(path, marker) if kind == "crafted" else BAD_FILES[kind](path)
    assert lad_eval([command, "--ckpt", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err, err
    assert "Traceback" not in err and TORCH_ADVICE not in err, err
    assert not marker.exists()


def test_encoder_checkpoint_that_is_not_one_is_a_config_error(tmp_path):
    from lad_drive.models.checkpoints import read_state_dict

    path = BAD_FILES["garbage"](tmp_path / "encoder.pt")
    with pytest.raises(ConfigError, match="not a readable PyTorch checkpoint") as info:
        read_state_dict(path, "state_dict", "model.vision_encoder.checkpoint")
    assert str(path) in str(info.value) and "model.vision_encoder.checkpoint" in str(info.value)
