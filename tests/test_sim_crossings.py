"""Pedestrians and cyclists crossing the route (benchmark tracks only): a contact is LB1.0's collision infraction
(a pedestrian: collisions_pedestrian, x 0.50; a cyclist, a vehicle in CARLA: collisions_vehicle, x 0.60), the
privileged expert yields to them, the `notice` track issues its notices near them, and the default world is
untouched: the default suites' routes and the expert's drive on them are pinned to values computed before
crossings existed."""

from __future__ import annotations

import hashlib
import json

import pytest

from lad_drive.eval.closed_loop import outcome_from_world_record
from lad_drive.eval.leaderboard import route_record
from lad_drive.sim import Control, EmbeddedWorld, ModuleSpec, RouteSpec, load_sim_config, load_suite
from lad_drive.sim.benchmark import load_benchmark_config

SMALL = ["sensors.cameras.width=64", "sensors.cameras.height=48"]
SPEED_MPS = 6.0  # the scripted car's cruise speed
CROSS_AT_M = 45.0


def crossing(kind="pedestrian", side=1, notice=None, **extra) -> dict:
    """A crossing timed to meet a car at SPEED_MPS: it reaches the route centre when the car reaches CROSS_AT_M."""
    offset, speed = 5.0, 1.5
    c = {"kind": kind, "route_s": CROSS_AT_M, "side": side, "start_offset_m": offset, "speed_mps": speed,
         "trigger_m": SPEED_MPS * offset / speed, "length_m": 0.5, "width_m": 0.6, "height_m": 1.8,
         "colour": [250, 120, 200], **extra}
    if notice:
        c["notice"] = notice
    return c


def straight(*crossings, length=90.0) -> RouteSpec:
    piece = ModuleSpec("straight", {"length": length, "lanes": 1, "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    return RouteSpec("crossing_test", "notice", (piece,), scene_seed=5, town_id=1, weather_id=1,
                     traffic_density=0.0, crossings=tuple(crossings))


@pytest.fixture(scope="module")
def world():
    return EmbeddedWorld(load_sim_config(SMALL))


def drive_through(world, route) -> dict:
    """Hold SPEED_MPS with the expert's steering and never brake for anything; the route's scored record."""
    world.reset(route)
    done = False
    while not done and world.tick < world.max_ticks():
        steer = world.expert_control().steer
        throttle = 0.8 if world.ego.speed < SPEED_MPS else 0.0
        done = world.advance(Control(steer, throttle, 0.0))
    return route_record(outcome_from_world_record(world.route_record(), 0, 0.0))


def drive_expert(world, route) -> dict:
    world.reset(route)
    done = False
    while not done and world.tick < world.max_ticks():
        done = world.advance(world.expert_control())
    return route_record(outcome_from_world_record(world.route_record(), 0, 0.0))


def test_a_pedestrian_crossing_in_front_of_a_car_that_drives_through_is_a_pedestrian_collision(world):
    record = drive_through(world, straight(crossing("pedestrian")))
    hits = record["infractions"]["collisions_pedestrian"]
    assert len(hits) == 1 and "type=walker.pedestrian.embedded and id=7000" in hits[0]
    assert record["status"] == "Completed"  # the route goes on, as in LB1.0 ...
    assert record["scores"]["score_penalty"] == pytest.approx(0.50)  # ... and the collision costs x 0.50
    assert record["scores"]["score_composed"] == pytest.approx(50.0)


def test_a_cyclist_is_a_vehicle_collision_as_in_carla(world):
    record = drive_through(world, straight(crossing("cyclist", side=-1, length_m=1.8, width_m=0.7)))
    assert record["infractions"]["collisions_pedestrian"] == []
    hits = record["infractions"]["collisions_vehicle"]
    assert len(hits) == 1 and "type=vehicle.embedded.bicycle" in hits[0]
    assert record["scores"]["score_penalty"] == pytest.approx(0.60)


def test_the_expert_yields_to_the_crossing_and_finishes_clean(world):
    record = drive_expert(world, straight(crossing("pedestrian")))
    assert record["status"] == "Completed" and record["scores"]["score_composed"] == pytest.approx(100.0)
    assert not any(record["infractions"].values())


def test_the_sensors_and_measurements_see_a_crossing_pedestrian(world):
    world.reset(straight(crossing("pedestrian")))
    while world.crossers[0].state == "waiting":
        world.advance(Control(0.0, 0.6, 0.0))
    assert world.measurements()["is_pedestrian_present"] == [7000]
    assert world.actors_data()["7000"]["tpe"] == 1
    assert any(box.actor_id == 7000 and box.kind == 1 for box in world._actors())


def test_a_notice_is_issued_before_the_crossing_for_its_ticks(world):
    notice = {"instruction_id": 50, "lead_m": 30.0, "ticks": 12}
    route = straight(crossing("pedestrian", notice=notice))
    obs = world.reset(route)
    shown = []
    while not world.done and world.tick < 200:
        if obs.notice_id is not None:
            shown.append((world.tick, world.progress))
            assert obs.notice_id == 50 and obs.notice_text  # a paraphrase of LMDrive's Notice-01
        obs, _ = world.step(world.expert_control())
    assert len(shown) == notice["ticks"]
    assert shown[0][1] >= CROSS_AT_M - notice["lead_m"]  # issued once the ego is lead_m before the crossing
    assert world.route_record()["notices"][0]["instruction_id"] == 50


def test_the_notice_track_routes_carry_crossings_with_notices():
    bench = load_benchmark_config()
    routes = load_suite("notice", seed=0)
    assert len(routes) == bench.tracks.notice.num_routes
    crossings = [c for r in routes for c in r.crossings]
    assert crossings and {c["kind"] for c in crossings} == {"pedestrian", "cyclist"}
    for c in crossings:
        assert c["notice"]["instruction_id"] == (50 if c["kind"] == "pedestrian" else 51)
        assert c["notice"]["lead_m"] > c["trigger_m"]
    assert RouteSpec.from_dict(json.loads(json.dumps(routes[0].to_dict()))) == routes[0]


# Computed from the default suites and world before crossings, misleading instructions and benchmark tracks existed
# (commit 64a8e49): sha256 of the JSON of every route spec, and the expert's drive on tiny seed 42 route 0 by what
# the scorer reads (ticks, completion, distance), not by a hash of sensor bytes: float reductions differ between
# CPUs (SIMD widths), so a byte hash would fail on another machine with nothing changed.
PINNED_SPECS = {("tiny", 42): "a0935a21ec5b2bf1", ("tiny", 0): "a7beccd686669ee8", ("train", 0): "a995f562f44ce4e6",
                ("train", 42): "adbed4b1b6439d63", ("crossroads", 42): "3dec929fd2eb0abd"}
PINNED_DRIVE = {"ticks": 202, "rc": 99.0635, "driven": 104.468}


@pytest.mark.parametrize(("suite", "seed"), sorted(PINNED_SPECS))
def test_the_default_suites_are_unchanged(suite, seed):
    specs = [s.to_dict() for s in load_suite(suite, seed)]
    assert all("crossings" not in s and "misleading" not in s for s in specs)
    digest = hashlib.sha256(json.dumps(specs, sort_keys=True).encode()).hexdigest()[:16]
    assert digest == PINNED_SPECS[(suite, seed)]


def test_the_default_world_drives_exactly_as_before():
    world = EmbeddedWorld()  # the default config: make train's closed-loop and synth world
    obs = world.reset(load_suite("tiny", 42)[0])
    done = False
    while not done:
        assert obs.notice_text is None
        obs, done = world.step(world.expert_control())
    record = world.route_record()
    assert "misleading" not in record and "notices" not in record
    assert record["ticks"] == PINNED_DRIVE["ticks"]
    assert record["route_completion"] == pytest.approx(PINNED_DRIVE["rc"], abs=1e-3)
    assert record["driven_distance"] == pytest.approx(PINNED_DRIVE["driven"], abs=1e-2)
