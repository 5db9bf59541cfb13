"""`lad-eval summarize` refuses scores no leaderboard-1.0 run can produce instead of averaging them.

NaN / inf would poison every mean, 1e9 or a boolean (``true`` is 1 in Python) would silently skew it, and a
negative route length turns the per-km rates negative. Each is a one-line error naming the file and the field.
"""

from __future__ import annotations

import json

import pytest

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import RouteOutcome, read_results, results_document, route_record


def _document() -> dict:
    record = route_record(RouteOutcome("RouteScenario_0", 0, 200.0, 100.0, True))
    return results_document([record], total_routes=1)


def _write(tmp_path, document: dict):
    path = tmp_path / "tiny_seed0.json"
    # json writes NaN / Infinity literals (as leaderboard runs that hit a bug do), and json.loads reads them back.
    path.write_text(json.dumps(document, allow_nan=True))
    return path


@pytest.mark.parametrize("key", ["score_route", "score_penalty", "score_composed"])
@pytest.mark.parametrize("value, problem", [
    (float("nan"), "not a finite number"),
    (float("inf"), "not a finite number"),
    (float("-inf"), "not a finite number"),
    (True, "not a finite number"),
    (1e9, "outside"),
    (-1.0, "outside"),
])
def test_impossible_scores_are_errors(tmp_path, key, value, problem):
    document = _document()
    document["_checkpoint"]["records"][0]["scores"][key] = value
    path = _write(tmp_path, document)
    with pytest.raises(CommandError, match=f"scores.{key} = .*{problem}") as info:
        read_results(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("length, problem", [
    (-200.0, "negative"), (float("nan"), "not a finite number"), (float("inf"), "not a finite number"),
    (False, "not a finite number"),
])
def test_impossible_route_lengths_are_errors(tmp_path, length, problem):
    document = _document()
    document["_checkpoint"]["records"][0]["meta"]["route_length"] = length
    with pytest.raises(CommandError, match=f"meta.route_length = .*{problem}"):
        read_results(_write(tmp_path, document))


def test_boolean_progress_is_not_a_route_count(tmp_path):
    document = _document()
    document["_checkpoint"]["progress"] = [True, True]
    parsed = read_results(_write(tmp_path, document))
    assert parsed.progress is None and parsed.partial


def test_cli_reports_a_nan_score_in_one_line_and_keeps_the_bounds_valid(tmp_path, capsys):
    """The bounds themselves stay valid (a route with RC 0 that never moved, one completed with IS 1); NaN is not."""
    edges = results_document([route_record(RouteOutcome("RouteScenario_0", 0, 0.0, 0.0, False)),
                              route_record(RouteOutcome("RouteScenario_1", 1, 50.0, 100.0, True))], total_routes=2)
    edge_file = tmp_path / "edges" / "tiny_seed0.json"
    edge_file.parent.mkdir()
    edge_file.write_text(json.dumps(edges))
    assert lad_eval(["summarize", str(edge_file), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["table"]["tiny"]["RC"] == 50.0
    document = _document()
    document["_checkpoint"]["records"][0]["scores"]["score_composed"] = float("nan")
    path = _write(tmp_path, document)
    assert lad_eval(["summarize", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and "score_composed" in err and "Traceback" not in err
