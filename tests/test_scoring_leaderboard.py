"""Leaderboard-1.0 records and results files: penalties, scores, the global record and the file format.

Every expected number is computed by hand in the test from the benchmark's definition:
DS = RC x IS per route, IS = product of penalty factors (ped 0.5, vehicle 0.6, layout 0.65, red light 0.7,
stop 0.8, outside lanes x (1 - pct/100)), global values = means over routes.
"""

from __future__ import annotations

import json

import pytest

from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import (
    FAILURE_DEVIATED,
    INFRACTION_KEYS,
    LABELS,
    InfractionEvent,
    RouteOutcome,
    global_record,
    penalty,
    read_results,
    results_document,
    route_record,
    write_results,
)


def _completed_with_two_infractions() -> dict:
    return route_record(
        RouteOutcome(
            route_id="RouteScenario_0",
            index=0,
            route_length=200.0,
            route_completion=100.0,
            completed=True,
            events=[
                InfractionEvent("collisions_vehicle", "Agent collided against object with type=vehicle"),
                InfractionEvent("red_light", "Agent ran a red light"),
            ],
            duration_game=30.0,
            duration_system=12.0,
        )
    )


def _deviated_half_way() -> dict:
    return route_record(
        RouteOutcome(
            route_id="RouteScenario_1",
            index=1,
            route_length=100.0,
            route_completion=50.0,
            completed=False,
            failure=FAILURE_DEVIATED,
            events=[
                InfractionEvent("collisions_layout", "Agent collided against object with type=static"),
                InfractionEvent("outside_route_lanes", "Agent went outside its route lanes (10%)", percentage=10.0),
                InfractionEvent("route_dev", "Agent deviated from the route"),
            ],
        )
    )


def test_penalty_factors_multiply():
    events = [InfractionEvent(k, "m") for k in ("collisions_pedestrian", "collisions_vehicle", "collisions_layout",
                                                "red_light", "stop_infraction")]
    assert penalty(events) == pytest.approx(0.5 * 0.6 * 0.65 * 0.7 * 0.8)
    assert penalty([InfractionEvent("outside_route_lanes", "m", percentage=25.0)]) == pytest.approx(0.75)
    # Route-ending events carry no factor.
    assert penalty([InfractionEvent(k, "m") for k in ("route_dev", "route_timeout", "vehicle_blocked")]) == 1.0


def test_route_record_has_the_lb1_layout_and_scores():
    record = _completed_with_two_infractions()
    assert set(record) == {"route_id", "index", "status", "infractions", "scores", "meta"}
    assert set(record["infractions"]) == set(INFRACTION_KEYS)
    assert record["status"] == "Completed"
    assert record["scores"]["score_route"] == 100.0
    assert record["scores"]["score_penalty"] == pytest.approx(0.6 * 0.7)
    assert record["scores"]["score_composed"] == pytest.approx(42.0)
    assert record["meta"] == {"duration_system": 12.0, "duration_game": 30.0, "route_length": 200.0}
    assert len(record["infractions"]["collisions_vehicle"]) == 1


def test_failed_route_keeps_its_completion_and_reason():
    record = _deviated_half_way()
    assert record["status"] == "Failed - Agent deviated from the route"
    assert record["scores"]["score_route"] == 50.0
    assert record["scores"]["score_penalty"] == pytest.approx(0.65 * 0.9)
    assert record["scores"]["score_composed"] == pytest.approx(50.0 * 0.585)


def test_global_record_means_and_the_lb1_per_km_quirk():
    records = [_completed_with_two_infractions(), _deviated_half_way()]
    glob = global_record(records, total_routes=2)
    assert glob["scores"]["score_composed"] == pytest.approx((42.0 + 29.25) / 2)
    assert glob["scores"]["score_route"] == pytest.approx(75.0)
    assert glob["scores"]["score_penalty"] == pytest.approx((0.42 + 0.585) / 2)
    # LB1.0 divides by score_route (a percentage) * length / 1000: route 0 -> 100*200/1000 = 20, route 1 -> 5.
    assert glob["infractions"]["collisions_vehicle"] == pytest.approx(1 / 20)
    assert glob["infractions"]["collisions_layout"] == pytest.approx(1 / 5)
    assert glob["infractions"]["route_dev"] == pytest.approx(1 / 5)
    assert glob["status"] == "Failed"
    assert glob["meta"]["exceptions"] == [["RouteScenario_1", 1, "Failed - Agent deviated from the route"]]


def test_zero_completion_floors_the_lb1_distance_at_one_metre():
    record = route_record(RouteOutcome("RouteScenario_0", 0, 100.0, 0.0, False,
                                       [InfractionEvent("collisions_vehicle", "m")]))
    assert global_record([record], 1)["infractions"]["collisions_vehicle"] == pytest.approx(1 / 0.001)


def test_results_file_round_trip(tmp_path):
    records = [_completed_with_two_infractions(), _deviated_half_way()]
    document = results_document(records, total_routes=2, sensors=["carla_camera"])
    assert document["labels"] == list(LABELS) and len(document["values"]) == 12
    assert document["values"][0] == f"{(42.0 + 29.25) / 2:.3f}"
    # LB1.0 flags any status that mentions "Agent" (route deviation included) as agent errors, still eligible.
    assert (document["entry_status"], document["eligible"]) == ("Finished with agent errors", True)
    path = write_results(tmp_path / "run_tiny.json", document)
    on_disk = json.loads(path.read_text())
    assert on_disk["_checkpoint"]["progress"] == [2, 2]
    parsed = read_results(path)
    assert not parsed.partial and len(parsed.records) == 2


def test_missing_routes_make_the_entry_ineligible_and_the_file_partial(tmp_path):
    document = results_document([_completed_with_two_infractions()], total_routes=3)
    assert (document["entry_status"], document["eligible"]) == ("Finished with missing data", False)
    parsed = read_results(write_results(tmp_path / "r.json", document))
    assert parsed.partial
    assert any("1 records for 3 routes" in p for p in parsed.problems)


def test_started_and_unknown_statuses_are_left_out_and_reported(tmp_path):
    started = dict(_deviated_half_way(), status="Started")
    weird = dict(_deviated_half_way(), status="Exploded", index=2)
    document = results_document([_completed_with_two_infractions(), started, weird], total_routes=3)
    parsed = read_results(write_results(tmp_path / "r.json", document))
    assert len(parsed.records) == 1
    assert any("'Started'" in p for p in parsed.problems)
    assert any("unknown status 'Exploded'" in p for p in parsed.problems)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not a JSON results file"),
        (json.dumps({"values": []}), "no _checkpoint.records"),
        (json.dumps({"_checkpoint": {"progress": [1, 1], "records": [{"status": "Completed"}]}}), "scores"),
        (json.dumps({"_checkpoint": {"progress": [0, 2], "records": []}}), "no finished route records"),
    ],
)
def test_malformed_files_raise_one_clear_error(tmp_path, content, message):
    path = tmp_path / "bad_tiny.json"
    path.write_text(content)
    with pytest.raises(CommandError, match=message):
        read_results(path)


def test_event_validation():
    with pytest.raises(ValueError, match="unknown infraction key"):
        InfractionEvent("collision", "m")
    with pytest.raises(ValueError, match="percentage"):
        InfractionEvent("outside_route_lanes", "m")
