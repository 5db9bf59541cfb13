"""`lad-eval summarize`: hand-made leaderboard-1.0 files reproduce Table 1 / Table 2 figures computed by hand.

Runs (one file each):
- tiny run 1: route A 200 m completed, vehicle collision + red light (IS 0.42, DS 42);
  route B 100 m, RC 50, layout collision + 10 % outside lanes + deviation (IS 0.585, DS 29.25).
- tiny run 2: one 100 m route completed cleanly (DS 100).
- short run: one 400 m route, RC 25, pedestrian collision, blocked (IS 0.5, DS 12.5).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import (
    FAILURE_BLOCKED,
    FAILURE_DEVIATED,
    INFRACTION_KEYS,
    InfractionEvent,
    RouteOutcome,
    results_document,
    route_record,
    write_results,
)
from lad_drive.eval.summarize import parse_file_arguments, summarize_files, to_latex, to_markdown, track_from_name


def _tiny_run_1():
    a = RouteOutcome("RouteScenario_0", 0, 200.0, 100.0, True, [
        InfractionEvent("collisions_vehicle", "vehicle"), InfractionEvent("red_light", "red light")])
    b = RouteOutcome("RouteScenario_1", 1, 100.0, 50.0, False, [
        InfractionEvent("collisions_layout", "layout"),
        InfractionEvent("outside_route_lanes", "outside", percentage=10.0),
        InfractionEvent("route_dev", "deviated")], failure=FAILURE_DEVIATED)
    return [route_record(a), route_record(b)]


def _tiny_run_2():
    return [route_record(RouteOutcome("RouteScenario_0", 0, 100.0, 100.0, True))]


def _short_run():
    return [route_record(RouteOutcome("RouteScenario_0", 0, 400.0, 25.0, False, [
        InfractionEvent("collisions_pedestrian", "pedestrian"), InfractionEvent("vehicle_blocked", "blocked")],
        failure=FAILURE_BLOCKED))]


@pytest.fixture
def run_files(tmp_path):
    paths = {}
    for name, records in (("tiny_seed0.json", _tiny_run_1()), ("tiny_seed1.json", _tiny_run_2()),
                          ("results_short.json", _short_run())):
        paths[name] = write_results(tmp_path / name, results_document(records, total_routes=len(records)))
    return paths


def test_track_comes_from_the_file_name_or_an_explicit_prefix(tmp_path):
    assert track_from_name("runs/LangAuto_Tiny_rep2.json") == "tiny"
    assert track_from_name("results_longest.json") is None  # "long" inside another word does not count
    assert parse_file_arguments(["long=eval/run3.json"]) == [("long", Path("eval/run3.json"))]
    unnamed = tmp_path / "run3.json"
    unnamed.write_text("{}")
    with pytest.raises(CommandError, match="TRACK=FILE"):
        parse_file_arguments([str(unnamed)])
    with pytest.raises(CommandError, match="no such results file"):
        parse_file_arguments([str(tmp_path / "tiny_missing.json")])


def test_table_1_reproduces_hand_computed_means(run_files):
    summary = summarize_files([str(p) for p in run_files.values()])
    run1 = summary["files"]["tiny_seed0.json"]
    assert set(run1) == {"DS", "RC", "IS", "infractions_lb1", "infractions_per_km"}
    assert run1["DS"] == pytest.approx((42.0 + 29.25) / 2)
    assert run1["RC"] == pytest.approx(75.0)
    assert run1["IS"] == pytest.approx((0.42 + 0.585) / 2)

    tiny = summary["table"]["tiny"]
    assert set(tiny) == {"DS", "RC", "IS"}
    assert tiny["DS"] == pytest.approx(((42.0 + 29.25) / 2 + 100.0) / 2)  # mean over the two runs
    assert tiny["RC"] == pytest.approx((75.0 + 100.0) / 2)
    assert summary["table"]["short"] == pytest.approx({"DS": 12.5, "RC": 25.0, "IS": 0.5})
    assert summary["table"]["mean"]["DS"] == pytest.approx((tiny["DS"] + 12.5) / 2)  # mean over tracks
    assert summary["runs_per_track"] == {"tiny": 2, "short": 1}


def test_each_track_mean_comes_with_a_bootstrap_interval_over_its_routes(run_files):
    """``ci95``: the percentile bootstrap of the mean over the track's routes (every run's routes pooled: 42, 29.25
    and 100 on tiny), so eight routes that cannot decide a mean say so; one route has no spread."""
    summary = summarize_files([str(p) for p in run_files.values()])
    tiny = summary["ci95"]["tiny"]
    assert tiny["routes"] == 3
    low, high = tiny["DS"]
    assert 29.25 <= low < (42.0 + 29.25 + 100.0) / 3 < high <= 100.0
    assert summary["ci95"]["short"]["routes"] == 1 and summary["ci95"]["short"]["DS"] == pytest.approx([12.5, 12.5])
    assert summary == summarize_files([str(p) for p in run_files.values()]), "the interval is seeded"
    assert "95 % interval of the mean over routes" in to_markdown(summary)


def test_table_2_lb1_rates_and_corrected_per_km_rates(run_files):
    summary = summarize_files([str(p) for p in run_files.values()])
    run1 = summary["files"]["tiny_seed0.json"]
    assert set(run1["infractions_lb1"]) == set(INFRACTION_KEYS) == set(run1["infractions_per_km"])
    # LB1.0: per route count / (score_route * length / 1000), summed: A -> 100*200/1000 = 20, B -> 50*100/1000 = 5.
    assert run1["infractions_lb1"]["collisions_vehicle"] == pytest.approx(1 / 20)
    assert run1["infractions_lb1"]["outside_route_lanes"] == pytest.approx(1 / 5)
    # Corrected: counts / km actually driven = 0.2 km (A) + 0.05 km (B).
    assert run1["infractions_per_km"]["collisions_vehicle"] == pytest.approx(1 / 0.25)
    assert run1["infractions_per_km"]["route_dev"] == pytest.approx(1 / 0.25)
    assert run1["infractions_per_km"]["collisions_pedestrian"] == 0.0
    # The leaderboard form is exactly 100x too small only when a file has a single route.
    short = summary["files"]["results_short.json"]
    assert short["infractions_per_km"]["collisions_pedestrian"] == pytest.approx(
        100 * short["infractions_lb1"]["collisions_pedestrian"])
    tiny_cv = summary["infractions"]["tiny"]["per_km"]["collisions_vehicle"]
    assert tiny_cv == pytest.approx((4.0 + 0.0) / 2)


def test_partial_files_are_reported_not_averaged(tmp_path, run_files):
    partial = write_results(tmp_path / "tiny_seed2.json", results_document(_tiny_run_2(), total_routes=16))
    summary = summarize_files([str(p) for p in run_files.values()] + [str(partial)])
    assert summary["excluded"] == ["tiny_seed2.json"]
    assert summary["runs"]["tiny_seed2.json"]["partial"] is True
    assert summary["runs_per_track"]["tiny"] == 2  # unchanged by the partial run
    assert "partial: tiny_seed2.json (excluded)" in to_markdown(summary)
    included = summarize_files([str(partial)], include_partial=True)
    assert included["table"]["tiny"]["DS"] == pytest.approx(100.0)


def test_markdown_and_latex_show_the_tables(run_files):
    summary = summarize_files([str(p) for p in run_files.values()])
    markdown = to_markdown(summary)
    assert "| Tiny DS | Tiny RC | Tiny IS | Short DS" in markdown and "Mean DS" in markdown
    assert "| CP | CV | CL | RL | SS | Off | RD | TO | AB |" in markdown
    latex = to_latex(summary)
    assert "\\multicolumn{3}{c}{Tiny}" in latex and "\\toprule" in latex


def test_cli_json_output_and_clean_errors(run_files, tmp_path, capsys):
    assert lad_eval(["summarize", *map(str, run_files.values()), "--format", "json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["table"]["short"]["DS"] == pytest.approx(12.5)
    bad = tmp_path / "tiny_broken.json"
    bad.write_text("{")
    assert lad_eval(["summarize", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not a JSON results file" in err and "Traceback" not in err
