"""The privileged expert as a row: it drives a model's routes through the same world and scorer (the ceiling)."""

from __future__ import annotations

import json

from lad_drive.eval.expert import run_expert_suite
from lad_drive.eval.leaderboard import read_results


def test_the_expert_drives_the_suite_through_the_same_scorer(tmp_path):
    out = tmp_path / "expert" / "tiny_seed0.json"
    document = run_expert_suite("tiny", seed=0, out_path=out, max_routes=1, progress=False)
    assert json.loads(out.read_text()) == json.loads(json.dumps(document))
    record = document["_checkpoint"]["records"][0]
    assert document["lad_drive"]["checkpoint"] == "<privileged expert>"
    # The demonstrations' driver finishes its own routes: a suite it cannot drive would be a broken benchmark.
    assert record["status"] == "Completed" and record["scores"]["score_route"] == 100.0
    parsed = read_results(out)  # what `lad-eval summarize` reads: a complete, valid results file
    assert not parsed.partial and [r["route_id"] for r in parsed.records] == [record["route_id"]]
