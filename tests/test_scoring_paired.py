"""`lad-eval summarize --compare A B`: a paired comparison of two results files on the routes both drove.

The difference is B − A per shared route id, its mean and a percentile bootstrap 95 % interval over routes; a
difference whose interval contains 0 is "not decided". Hand-made files: clean 100 m routes whose completion sets
DS = RC (IS 1), so every figure below can be checked by hand.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import RouteOutcome, read_results, results_document, route_record, write_results
from lad_drive.eval.paired import BootstrapSettings, compare_results, decided, paired_bootstrap


def _file(path, completions: dict[str, float]):
    records = [route_record(RouteOutcome(route, i, 100.0, rc, rc >= 100.0))
               for i, (route, rc) in enumerate(completions.items())]
    return write_results(path, results_document(records, total_routes=len(records)))


def test_difference_is_b_minus_a_over_the_shared_routes_matched_by_id(tmp_path):
    a = _file(tmp_path / "a.json", {"r0": 40.0, "r1": 60.0, "r2": 80.0, "only_a": 0.0})
    b = _file(tmp_path / "b.json", {"r2": 90.0, "r1": 70.0, "r0": 50.0, "only_b": 100.0})  # other order
    out = compare_results(read_results(a), read_results(b))
    assert out["routes"] == 3  # only_a / only_b are left out
    assert out["DS"]["mean_a"] == pytest.approx(60.0) and out["DS"]["mean_b"] == pytest.approx(70.0)
    assert out["DS"]["mean_difference"] == pytest.approx(10.0)
    # every route improves by exactly 10: every resample has mean 10, the interval is that point, and it is decided
    assert out["DS"]["ci95"] == pytest.approx([10.0, 10.0]) and decided(out["DS"])
    assert out["IS"]["mean_difference"] == pytest.approx(0.0) and not decided(out["IS"])


def test_mixed_differences_give_an_interval_around_their_mean_that_contains_zero():
    differences = np.array([30.0, -20.0, 10.0, -15.0, 5.0, -10.0])
    low, high = paired_bootstrap(differences, BootstrapSettings(resamples=4000, seed=1))
    assert low < differences.mean() < high and low < 0.0 < high
    assert (low, high) == paired_bootstrap(differences, BootstrapSettings(resamples=4000, seed=1))  # seeded


def test_repeated_routes_count_once_with_their_mean(tmp_path):
    a = _file(tmp_path / "a.json", {"r0": 50.0, "r1": 50.0})
    records = [route_record(RouteOutcome(r, i, 100.0, rc, False))
               for i, (r, rc) in enumerate([("r0", 20.0), ("r0", 40.0), ("r1", 50.0)])]
    b = write_results(tmp_path / "b.json", results_document(records, total_routes=3))
    out = compare_results(read_results(a), read_results(b))
    assert out["routes"] == 2 and out["RC"]["mean_b"] == pytest.approx((30.0 + 50.0) / 2)


def test_no_shared_route_is_a_clear_error(tmp_path):
    a = _file(tmp_path / "a.json", {"tiny_42_0000": 50.0})
    b = _file(tmp_path / "b.json", {"tiny_7_0000": 50.0})
    with pytest.raises(CommandError, match="share no route id"):
        compare_results(read_results(a), read_results(b))
    assert lad_eval(["summarize", "--compare", str(a), str(b)]) == 2


def test_cli_json_has_the_documented_schema(tmp_path, capsys):
    a = _file(tmp_path / "a.json", {"r0": 40.0, "r1": 60.0})
    b = _file(tmp_path / "b.json", {"r0": 60.0, "r1": 70.0})
    assert lad_eval(["summarize", "--compare", str(a), str(b), "--format", "json", "--resamples", "500"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"routes", "DS", "RC", "IS"} and out["routes"] == 2
    for metric in ("DS", "RC", "IS"):
        assert set(out[metric]) == {"mean_a", "mean_b", "mean_difference", "ci95"} and len(out[metric]["ci95"]) == 2
    assert out["DS"]["mean_difference"] == pytest.approx(15.0)


def test_cli_markdown_flags_what_the_routes_do_not_decide(tmp_path, capsys):
    a = _file(tmp_path / "a.json", {"r0": 40.0, "r1": 60.0, "r2": 50.0})
    b = _file(tmp_path / "b.json", {"r0": 60.0, "r1": 40.0, "r2": 55.0})
    assert lad_eval(["summarize", "--compare", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    assert "3 shared routes" in text and "not decided (CI contains 0)" in text
    assert lad_eval(["summarize", str(a), "--compare", str(a), str(b)]) == 2  # files and --compare: one or the other


def test_repeated_compare_pools_pairs_whose_route_ids_repeat(tmp_path, capsys):
    """One pair per training seed: the seeds' runs drive the same validation route ids, which must count as
    different routes; each pair is matched within itself and the interval is over the pool."""
    a1 = _file(tmp_path / "a1.json", {"r0": 40.0, "r1": 60.0})
    b1 = _file(tmp_path / "b1.json", {"r0": 50.0, "r1": 70.0})
    a2 = _file(tmp_path / "a2.json", {"r0": 80.0, "r1": 20.0})
    b2 = _file(tmp_path / "b2.json", {"r0": 90.0, "r1": 30.0})
    args = ["summarize", "--compare", str(a1), str(b1), "--compare", str(a2), str(b2), "--format", "json"]
    assert lad_eval(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["routes"] == 4 and out["pairs"] == 2
    assert out["DS"]["mean_a"] == pytest.approx(50.0) and out["DS"]["ci95"] == pytest.approx([10.0, 10.0])
    assert lad_eval(["summarize", "--compare", str(a1), str(b1), "--compare", str(a2), str(b2)]) == 0
    assert "4 shared routes" in capsys.readouterr().out
    other = _file(tmp_path / "other.json", {"elsewhere": 50.0})
    assert lad_eval(["summarize", "--compare", str(a1), str(b1), "--compare", str(a2), str(other)]) == 2
    assert "share no route id" in capsys.readouterr().err
