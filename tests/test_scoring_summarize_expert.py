"""The expert as a row of `lad-eval summarize`: the privileged expert's DS / RC / IS per track is printed beside
the model's (its ceiling) and never averaged with the model's runs.

Hand-made files: model tiny run DS 50 (RC 50, one route), model short run DS 25; expert tiny DS 100, expert short
RC 80 with a vehicle collision (IS 0.6, DS 48).
"""

from __future__ import annotations

import json

import pytest

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import InfractionEvent, RouteOutcome, results_document, route_record, write_results
from lad_drive.eval.summarize import EXPERT_ROW, summarize_files, to_latex, to_markdown

EXPERT = {"world": "embedded", "checkpoint": "<privileged expert>"}
MODEL = {"world": "embedded", "checkpoint": "runs/x/last.ckpt"}


def write(path, rc: float, events=(), extra=None):
    outcome = RouteOutcome("tiny_0_0000", 0, 100.0, rc, rc == 100.0, list(events))
    return write_results(path, results_document([route_record(outcome)], 1, extra=extra))


@pytest.fixture
def run(tmp_path):
    """A ``make train`` run folder: eval/closed_loop/ (the model) and eval/expert/ (the expert) per suite."""
    files = {
        "model_tiny": write(tmp_path / "eval" / "closed_loop" / "tiny_seed0.json", 50.0, extra=MODEL),
        "model_short": write(tmp_path / "eval" / "closed_loop" / "short_seed0.json", 25.0, extra=MODEL),
        "expert_tiny": write(tmp_path / "eval" / "expert" / "tiny_seed0.json", 100.0, extra=EXPERT),
        "expert_short": write(tmp_path / "eval" / "expert" / "short_seed0.json", 80.0,
                              [InfractionEvent("collisions_vehicle", "vehicle")], extra=EXPERT),
    }
    return files


def test_the_expert_beside_a_run_is_its_ceiling_row(run):
    summary = summarize_files([str(run["model_tiny"]), str(run["model_short"])])
    assert summary["table"]["tiny"]["DS"] == pytest.approx(50.0)  # the model alone
    assert summary["table"]["mean"]["DS"] == pytest.approx(37.5)
    expert = summary["expert"]["table"]
    assert expert["tiny"] == pytest.approx({"DS": 100.0, "RC": 100.0, "IS": 1.0})
    assert expert["short"] == pytest.approx({"DS": 48.0, "RC": 80.0, "IS": 0.6})
    assert expert["mean"]["DS"] == pytest.approx(74.0)
    markdown = to_markdown(summary)
    assert f"| {EXPERT_ROW} | 100.0 | 100.0 | 1.00 | 48.0 | 80.0 | 0.60 | 74.0 | 90.0 | 0.80 |" in markdown
    assert "| LAD-Drive | 50.0 | 50.0 | 1.00 | 25.0 | 25.0 | 1.00 | 37.5 | 37.5 | 1.00 |" in markdown
    assert EXPERT_ROW in to_latex(summary)


def test_expert_files_given_as_runs_or_explicitly_are_never_averaged_with_the_model(run):
    mixed = summarize_files([str(run["model_tiny"]), str(run["expert_tiny"])], find_expert=False)
    assert mixed["table"]["tiny"]["DS"] == pytest.approx(50.0) and list(mixed["files"]) == ["tiny_seed0.json"]
    assert mixed["expert"]["table"]["tiny"]["DS"] == pytest.approx(100.0)
    explicit = summarize_files([str(run["model_tiny"])], expert=[f"tiny={run['expert_short']}"])
    assert explicit["expert"]["table"]["tiny"]["DS"] == pytest.approx(48.0)  # the named file, not the sibling
    with pytest.raises(CommandError, match="no results files of a model"):
        summarize_files([str(run["expert_tiny"])])


def test_without_an_expert_file_the_summary_is_unchanged(run, tmp_path):
    alone = write(tmp_path / "elsewhere" / "tiny_seed0.json", 50.0)
    summary = summarize_files([str(alone)])
    assert "expert" not in summary and EXPERT_ROW not in to_markdown(summary)
    assert "expert" not in summarize_files([str(run["model_tiny"])], find_expert=False)


def test_the_cli_prints_the_expert_row(run, capsys):
    assert lad_eval(["summarize", str(run["model_tiny"]), str(run["model_short"])]) == 0
    out = capsys.readouterr().out
    assert f"| {EXPERT_ROW} | 100.0 |" in out and "| expert |" in out
    assert lad_eval(["summarize", str(run["model_tiny"]), "--no-find-expert"]) == 0
    assert EXPERT_ROW not in capsys.readouterr().out
    assert lad_eval(["summarize", str(run["model_tiny"]), "--format", "json",
                     "--expert", str(run["expert_short"])]) == 0
    assert json.loads(capsys.readouterr().out)["expert"]["table"]["short"]["DS"] == pytest.approx(48.0)
