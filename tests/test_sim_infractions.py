"""Each leaderboard-1.0 infraction of the embedded world fires in a situation built for it (and only then)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lad_drive.sim import Control, EmbeddedWorld, ModuleSpec, RouteSpec, load_sim_config
from lad_drive.sim.infractions import (
    INFRACTION_KEYS,
    STATUS_BLOCKED,
    STATUS_COMPLETED,
    STATUS_DEVIATED,
    STATUS_TIMEOUT,
)
from lad_drive.sim.vehicles import TrafficVehicle

SMALL = ["sensors.cameras.width=32", "sensors.cameras.height=24", "sensors.lidar.channels=2"]


def route(length=60.0, lanes=1, density=0.0) -> RouteSpec:
    piece = ModuleSpec("straight", {"length": length, "lanes": lanes, "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    return RouteSpec("infraction_test", "tiny", (piece,), scene_seed=11, town_id=1, weather_id=0,
                     traffic_density=density)


def make_world(*overrides: str) -> EmbeddedWorld:
    return EmbeddedWorld(load_sim_config([*SMALL, *overrides]))


def run(world, control: Control, ticks: int) -> bool:
    done = False
    for _ in range(ticks):
        done = world.advance(control)
        if done:
            break
    return done


def counts(world) -> dict[str, int]:
    return {k: len(v) for k, v in world.route_record()["infractions"].items()}


def test_expert_completes_a_clean_route_without_infractions():
    world = make_world()
    world.reset(route(length=50.0))
    for _ in range(world.max_ticks()):
        if world.advance(world.expert_control()):
            break
    rec = world.route_record()
    assert rec["status"] == STATUS_COMPLETED
    assert rec["route_completion"] >= 99.0
    assert set(rec["infractions"]) == set(INFRACTION_KEYS)
    assert all(not v for v in rec["infractions"].values())
    # Expected game time: ~50 m at <= 6.5 m/s plus the start-up; the driven distance matches the route.
    assert 7.0 < rec["duration_game"] < 20.0
    assert rec["driven_distance"] == pytest.approx(rec["route_length"], rel=0.05)


def test_vehicle_collision_is_counted_once_per_contact():
    world = make_world()
    world.reset(route())
    h = float(world.ego.heading)
    other = TrafficVehicle(world.road, world.ego.position + 8.0 * np.array([math.cos(h), math.sin(h)]), h, 0.0,
                           target_speed=0.0, enable_lane_change=False)
    other.actor_id, other.check_collisions = 77, False
    world.road.vehicles.append(other)
    world.traffic.append(other)
    run(world, Control(throttle=0.8), 40)  # drive into the parked car and keep pushing
    c = counts(world)
    assert c["collisions_vehicle"] == 1, "contacts with the same car within the cooldown are one collision"
    assert "id=77" in world.route_record()["infractions"]["collisions_vehicle"][0]
    assert c["collisions_layout"] == 0


def test_leaving_the_road_is_a_layout_collision_and_counts_outside_route_lanes():
    world = make_world()
    world.reset(route(length=80.0))
    run(world, Control(throttle=0.5), 15)
    run(world, Control(steer=0.5, throttle=0.4), 20)  # hard right, off the road edge
    rec = world.route_record()
    assert len(rec["infractions"]["collisions_layout"]) >= 1
    assert rec["outside_route_lanes_pct"] > 0
    assert "outside its route lanes" in rec["infractions"]["outside_route_lanes"][0]


def test_driving_in_the_oncoming_lane_is_outside_route_lanes_but_no_collision():
    world = make_world()
    world.reset(route(length=80.0))
    w = float(world.cfg.world.road.lane_width_m)
    world.ego.position = world.ego.position + np.array([0.0, -w])  # into the oncoming lane (to the left)
    run(world, Control(throttle=0.5), 40)
    rec = world.route_record()
    assert rec["outside_route_lanes_pct"] > 80.0
    assert not rec["infractions"]["collisions_layout"]


def test_route_deviation_ends_the_route():
    world = make_world()
    world.reset(route())
    world.ego.position = world.ego.position + np.array([0.0, 35.0])  # 35 m off the route (> 30 m)
    assert run(world, Control(), 1)
    rec = world.route_record()
    assert rec["status"] == STATUS_DEVIATED and len(rec["infractions"]["route_dev"]) == 1


def test_standing_still_gets_the_agent_blocked():
    world = make_world("world.infractions.blocked_time_s=2.0")
    world.reset(route())
    assert run(world, Control(brake=1.0), 100)
    rec = world.route_record()
    assert rec["status"] == STATUS_BLOCKED and len(rec["infractions"]["vehicle_blocked"]) == 1
    assert rec["duration_game"] == pytest.approx(2.0, abs=0.11)


def test_slow_driving_times_out_at_0_8_s_per_metre_plus_5_s():
    world = make_world("world.infractions.blocked_time_s=1000")
    world.reset(route(length=20.0))
    expected = 0.8 * world.scene.route.length + 5.0
    assert world.monitor.timeout_s == pytest.approx(expected)
    assert run(world, Control(brake=1.0), int(expected / world.tick_s) + 5)
    rec = world.route_record()
    assert rec["status"] == STATUS_TIMEOUT and rec["infractions"]["route_timeout"] == ["Route timeout."]
    assert rec["duration_game"] == pytest.approx(expected, abs=0.11)


def signalised_route() -> RouteSpec:
    approach = ModuleSpec("straight", {"length": 40.0, "lanes": 1, "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    return RouteSpec("light_test", "tiny", (approach, ModuleSpec("intersection", {"turn": "S", "lights": True})),
                     scene_seed=3, town_id=1, weather_id=0, traffic_density=0.0)


def ego_light(world):
    return next(light for light in world.scene.lights if light.route_s is not None)


@pytest.mark.parametrize("offset_s, expected", [(12.0, 1), (0.0, 0)])
def test_driving_through_the_stop_line_on_red_is_a_red_light_infraction(offset_s, expected):
    """Phase offset 12 s: the ego's light is red for the first 12 s of game time; offset 0: green for 9 s."""
    world = make_world()
    world.reset(signalised_route())
    light = ego_light(world)
    world.lights.offsets[light.junction] = offset_s
    while world.progress < light.route_s + 2.0:
        world.advance(Control(throttle=0.6))
    assert world.monitor.game_time < 9.0
    rec = world.route_record()
    assert len(rec["infractions"]["red_light"]) == expected
    if expected:
        assert f"red light {light.light_id}" in rec["infractions"]["red_light"][0]


def test_the_expert_stops_at_red_and_the_light_is_in_the_measurements():
    world = make_world()
    world.reset(signalised_route())
    light = ego_light(world)
    world.lights.offsets[light.junction] = 12.0  # red until t = 12 s
    stopped_before_line = False
    for _ in range(world.max_ticks()):
        m = world.measurements()
        actors = world.actors_data()
        if m["affected_light_id"] is not None:
            assert m["affected_light_id"] == light.light_id
            entry = actors[str(light.light_id)]
            assert entry["tpe"] == 2 and entry["sta"] in (0, 1, 2)
            assert (m["is_red_light_present"] == [light.light_id]) == (entry["sta"] == 0)
        if world.monitor.game_time > 10.0 and world.ego.speed < 0.05:
            stopped_before_line |= world.progress < light.route_s
        if world.advance(world.expert_control()):
            break
    rec = world.route_record()
    assert stopped_before_line and rec["status"] == STATUS_COMPLETED
    assert not rec["infractions"]["red_light"]
