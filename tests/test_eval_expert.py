"""The privileged expert as a row: it drives a model's routes through the same world and scorer (the ceiling)."""

from __future__ import annotations

import json

import pytest

from lad_drive.eval.expert import run_expert_suite
from lad_drive.eval.leaderboard import RouteOutcome, read_results, results_document, route_record, write_results
from lad_drive.eval.summarize import EXPERT_ROW, summarize_files, to_markdown


@pytest.fixture(scope="module")
def expert_run(tmp_path_factory):
    """The expert on the first tiny route, written where ``make train``'s expert stage writes it."""
    run_dir = tmp_path_factory.mktemp("run")
    out = run_dir / "eval" / "expert" / "tiny_seed0.json"
    return run_dir, out, run_expert_suite("tiny", seed=0, out_path=out, max_routes=1, progress=False)


def test_the_expert_drives_the_suite_through_the_same_scorer(expert_run):
    _, out, document = expert_run
    assert json.loads(out.read_text()) == json.loads(json.dumps(document))
    record = document["_checkpoint"]["records"][0]
    assert document["lad_drive"]["checkpoint"] == "<privileged expert>"
    # The demonstrations' driver finishes its own routes: a suite it cannot drive would be a broken benchmark.
    assert record["status"] == "Completed" and record["scores"]["score_route"] == 100.0
    parsed = read_results(out)  # what `lad-eval summarize` reads: a complete, valid results file
    assert not parsed.partial and [r["route_id"] for r in parsed.records] == [record["route_id"]]


def test_summarize_prints_the_expert_beside_the_run_it_belongs_to(expert_run):
    run_dir, _, document = expert_run
    route_id = document["_checkpoint"]["records"][0]["route_id"]
    model = write_results(run_dir / "eval" / "closed_loop" / "tiny_seed0.json", results_document(
        [route_record(RouteOutcome(route_id, 0, 100.0, 40.0, False))], 1, extra={"checkpoint": "last.ckpt"}))
    summary = summarize_files([str(model)])
    assert summary["table"]["tiny"]["DS"] == pytest.approx(40.0)
    assert summary["expert"]["table"]["tiny"]["DS"] == pytest.approx(100.0)
    assert f"| {EXPERT_ROW} | 100.0 | 100.0 | 1.00 |" in to_markdown(summary)


def test_the_expert_drives_the_benchmark_tracks_through_the_same_scorer(tmp_path):
    """A benchmark track is a suite name like any other; its records carry what the track adds (notices,
    misleading instructions given), and its route ids do not depend on the run's seed."""
    notice = run_expert_suite("notice", seed=3, out_path=tmp_path / "notice_seed3.json", max_routes=1, progress=False)
    record = notice["_checkpoint"]["records"][0]
    assert record["route_id"] == "notice_v1_0000" and record["status"] == "Completed"
    assert record["meta"]["notices"] and not any(record["infractions"].values())  # the expert yields
    misleading = run_expert_suite("misleading", seed=4, max_routes=1, progress=False)
    assert misleading["_checkpoint"]["records"][0]["route_id"] == "misleading_v1_0000"
    assert "misleading" in misleading["_checkpoint"]["records"][0]["meta"]
