"""Misleading instructions (LMDrive's agent; the `misleading` benchmark track): on an instruction change, with
probability p, the agent is given an instruction the road cannot satisfy for a fixed number of observations, and
the route is scored as usual, so a driver that obeys pays for it through the same LB1.0 scorer."""

from __future__ import annotations

import dataclasses

import pytest

from lad_drive.eval.closed_loop import outcome_from_world_record
from lad_drive.eval.leaderboard import route_record
from lad_drive.sim import Control, EmbeddedWorld, ModuleSpec, RouteSpec, load_sim_config, load_suite
from lad_drive.sim.navigation import MISLEADING_LANE, MISLEADING_STRAIGHT, misleading_instruction

SMALL = ["sensors.cameras.width=64", "sensors.cameras.height=48"]
STEPS = 20


def route(misleading=None) -> RouteSpec:
    """60 m of one-lane road, then a right turn at an intersection: the instruction changes to Turn-02-R before it."""
    approach = ModuleSpec("straight", {"length": 60.0, "lanes": 1, "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    return RouteSpec("misleading_test", "misleading", (approach, ModuleSpec("intersection", {"turn": "R"})),
                     scene_seed=3, town_id=1, weather_id=1, traffic_density=0.0, misleading=misleading)


@pytest.fixture(scope="module")
def world():
    return EmbeddedWorld(load_sim_config(SMALL))


def instructions(world, spec, driver) -> tuple[list[int], dict]:
    """The instruction id of every observation while ``driver(world, obs)`` drives, and the scored record."""
    obs = world.reset(spec)
    ids = []
    done = False
    while not done and world.tick < world.max_ticks():
        ids.append(obs.instruction_id)
        obs, done = world.step(driver(world, obs))
    return ids, route_record(outcome_from_world_record(world.route_record(), 0, 0.0))


def expert(world, obs) -> Control:
    """Ignores the instruction altogether: what a driver that does not obey a misleading instruction does."""
    return world.expert_control()


def test_with_p_1_every_change_gives_a_misleading_instruction_for_exactly_the_configured_steps(world):
    clean, _ = instructions(world, route(), expert)
    misled, _ = instructions(world, route({"probability": 1.0, "steps": STEPS}), expert)
    assert len(misled) == len(clean)  # the expert ignores instructions: the same drive, tick for tick
    changes = [t for t in range(1, len(clean)) if clean[t] != clean[t - 1]]
    assert changes, "the route must change its instruction"
    for t in changes:
        window = misled[t:t + STEPS]
        assert len(window) == STEPS and all(i != clean[t] for i in window)
        # One-lane road, lane 0: the left of it is the oncoming lane, so "switch one lane to the left".
        assert set(window) == {MISLEADING_LANE["L"][1]}
        assert misled[t + STEPS] == clean[t + STEPS]  # and then the true instruction again
    events = world.route_record()["misleading"]
    assert [e["tick"] for e in events] == changes and all(e["steps"] == STEPS for e in events)


def test_with_p_0_or_on_a_default_route_nothing_changes(world):
    clean, record = instructions(world, route(), expert)
    never, _ = instructions(world, route({"probability": 0.0, "steps": STEPS}), expert)
    assert never == clean
    assert "misleading" not in record["meta"]


def test_a_driver_that_obeys_pays_in_route_deviation_and_completion(world):
    """Obeying "switch one lane to the left" here means leaving the road to the left: the LB1.0 scorer ends the
    route as deviated, with its completion and driving score below the driver's that ignores the instruction."""
    misleading = {"probability": 1.0, "steps": STEPS}
    _, ignoring = instructions(world, route(misleading), expert)

    def obeying(world, obs):
        if obs.instruction_id == MISLEADING_LANE["L"][1] or world.tick > obeying.since:
            obeying.since = min(obeying.since, world.tick)
            steer = -0.3 if world.tick < obeying.since + STEPS else 0.0  # left, then on in that direction
            return Control(steer, 0.5 if world.ego.speed < 6.0 else 0.0, 0.0)
        return world.expert_control()

    obeying.since = 10**9
    _, obeyed = instructions(world, route(misleading), obeying)
    assert ignoring["status"] == "Completed" and ignoring["scores"]["score_composed"] == pytest.approx(100.0)
    assert obeyed["status"] == "Failed - Agent deviated from the route"
    assert obeyed["infractions"]["route_dev"]
    assert obeyed["scores"]["score_route"] < ignoring["scores"]["score_route"]
    assert obeyed["scores"]["score_composed"] < ignoring["scores"]["score_composed"]


def test_the_misleading_instruction_is_one_the_road_cannot_satisfy():
    assert misleading_instruction("Turn-04-L", 0, 1) == MISLEADING_STRAIGHT  # T-junction: no straight on
    assert misleading_instruction("Follow-02-s1", 0, 2) == MISLEADING_LANE["L"]  # leftmost: oncoming lanes
    assert misleading_instruction("Turn-02-L", 1, 2) == MISLEADING_LANE["R"]  # rightmost: the road edge
    assert misleading_instruction("Follow-02-s1", 1, 3) is None  # a middle lane: both changes are possible


def test_the_misleading_track_is_the_tiny_routes_with_lmdrive_settings():
    routes = load_suite("misleading", seed=0)
    assert len(routes) == 16 and all(r.misleading == {"probability": 0.2, "steps": 20} for r in routes)
    again = load_suite("misleading", seed=7)  # the track's routes do not depend on a run's seed
    assert [r.route_id for r in again] == [r.route_id for r in routes] and again == routes
    base = load_suite("langauto_tiny", seed=0)
    assert [dataclasses.replace(r, route_id="", suite="", misleading=None) for r in routes] == \
        [dataclasses.replace(r, route_id="", suite="") for r in base]  # same roads as langauto_tiny


class ToldAgent:
    """The closed loop's agent interface (reset, step, last), driving straight on and noting what it is told."""

    last = None

    def reset(self, noise_seed: int) -> None:
        self.told: list[int] = []

    def step(self, obs, timestamp: float) -> Control:
        self.told.append(obs.instruction_id)
        return Control(0.0, 0.5 if obs.speed < 5.0 else 0.0, 0.0)


def test_the_closed_loop_hands_the_agent_the_misleading_instruction_and_records_it(world, tmp_path):
    from lad_drive.agent.config import load_agent_config
    from lad_drive.eval.closed_loop import _drive_route

    agent = ToldAgent()
    record = _drive_route(agent, world, route({"probability": 1.0, "steps": STEPS}), 0, 0,
                          load_agent_config().closed_loop, "misleading", tmp_path / "misleading_seed0.json", False)
    first = record["meta"]["misleading"][0]
    t = first["tick"]
    assert first["instruction_id"] not in (agent.told[t - 1], first["instead_of"])  # the change, misled
    assert agent.told[t:t + STEPS] == [first["instruction_id"]] * STEPS and agent.told[t + STEPS] == first["instead_of"]
