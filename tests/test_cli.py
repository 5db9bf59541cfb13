"""The console scripts are installed, start, and document every subcommand."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from data_tools.cli import SUBCOMMANDS as DATA_SUBCOMMANDS
from lad_drive.cli.evaluate import SUBCOMMANDS as EVAL_SUBCOMMANDS

BIN = Path(sys.executable).parent


def _run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("script", ["lad-data", "lad-train", "lad-eval"])
def test_console_script_help(script):
    exe = shutil.which(script, path=str(BIN)) or shutil.which(script)
    assert exe, f"{script} is not installed (pip install -e .)"
    out = _run(exe, "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip()


@pytest.mark.parametrize("name", sorted(DATA_SUBCOMMANDS))
def test_lad_data_subcommand_help(name):
    out = _run(str(BIN / "lad-data"), name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage: lad-data " + name in out.stdout


@pytest.mark.parametrize("name", sorted(EVAL_SUBCOMMANDS))
def test_lad_eval_subcommand_help(name):
    out = _run(str(BIN / "lad-eval"), name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage: lad-eval " + name in out.stdout


def test_unknown_subcommand_fails_cleanly():
    out = _run(str(BIN / "lad-data"), "no-such-command")
    assert out.returncode != 0
    assert "Traceback" not in out.stderr


def test_lad_train_user_error_is_one_line_and_exit_2(lad_env):
    # The paper experiment without its anchors: a clear message naming what to run / set, no traceback.
    out = _run(str(BIN / "lad-train"), "experiment=paper", "pipeline.stages=[train]")
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert "lad-train: error:" in out.stderr and "anchors" in out.stderr


def test_lad_train_composes_the_groups_it_loads_with_its_own_hydra(lad_env):
    """Inside `lad-train` (a running Hydra app) the stages load conf/sim and conf/agent through the same loader as
    everywhere else: it composes them with the app's Hydra, which allows no second context."""
    out = _run(str(BIN / "lad-train"), "experiment=tiny", "pipeline.stages=[expert]",
               "pipeline.closed_loop_max_routes=1")
    assert out.returncode == 0, out.stderr[-2000:]
    results = list((lad_env / "outputs").rglob("eval/expert/tiny_seed42.json"))
    assert len(results) == 1 and "Traceback" not in out.stderr
