"""The expert's path from the car's state (lad_drive/sim/expert_rollout.py): the DAgger label of a learner's tick.

Contract: from any state the rollout is where the expert would be ``WAYPOINT_FRAME_OFFSETS`` ticks later; on the
expert's own drive that is (nearly) the recorded future, the other cars only being extrapolated; asking for it
changes nothing in the world, so a drive is the same with or without the labels.
"""

from __future__ import annotations

import numpy as np
import pytest

from lad_drive.constants import WAYPOINT_FRAME_OFFSETS
from lad_drive.data.frames import gps_to_carla_world
from lad_drive.sim.expert_rollout import expert_future


def _expert_drive(label: bool, ticks: int = 120):
    from lad_drive.sim import EmbeddedWorld, load_suite
    from lad_drive.sim.config import load_sim_config

    cfg = load_sim_config()
    cfg.sensors.cameras.width, cfg.sensors.cameras.height = 64, 48
    world = EmbeddedWorld(cfg)
    world.reset(load_suite("tiny", 0, cfg)[0])
    gps, futures = [], []
    for _ in range(ticks):
        if label:
            futures.append(expert_future(world))
        gps.append(world.gps())
        world.advance(world.expert_control())
    return np.array(gps), np.array(futures)


@pytest.fixture(scope="module")
def drives():
    return _expert_drive(label=False), _expert_drive(label=True)


def test_asking_the_expert_changes_nothing_in_the_world(drives):
    (plain, _), (labelled, _) = drives
    assert np.array_equal(plain, labelled)


def test_on_the_experts_own_drive_the_rollout_is_the_recorded_future(drives):
    _, (gps, futures) = drives
    assert futures.shape == (len(gps), len(WAYPOINT_FRAME_OFFSETS), 2)
    frames = np.arange(len(gps) - max(WAYPOINT_FRAME_OFFSETS))
    recorded = gps[frames[:, None] + np.asarray(WAYPOINT_FRAME_OFFSETS)[None]]
    error = np.linalg.norm(futures[frames] - recorded, axis=2)
    assert np.median(error[:, -1]) < 0.05, "the same controller from the same state drives the same path"
    assert np.all(np.percentile(error, 90, axis=0) < 1.0), "other cars only extrapolated: small differences"


def test_the_rollout_starts_where_the_car_is_not_where_the_route_is():
    """Off the route the expert steers back: the label is a way back, not the route's own points."""
    from lad_drive.sim import EmbeddedWorld, load_suite
    from lad_drive.sim.config import load_sim_config

    cfg = load_sim_config()
    world = EmbeddedWorld(cfg)
    world.reset(load_suite("tiny", 0, cfg)[0])
    for _ in range(20):
        world.advance(world.expert_control())
    route = world.scene.route
    world.ego.position = world.ego.position + 1.5 * np.array([-np.sin(world.ego.heading), np.cos(world.ego.heading)])
    before = route.project(np.asarray(world.ego.position), world.progress, 25.0)[1]
    future = expert_future(world)
    end = np.array(gps_to_carla_world(*future[-1]))
    after = route.project(end, world.progress, 40.0)[1]
    assert before > 1.4 and after < 0.5, f"{before:.2f} m off at the start, {after:.2f} m after 2.5 s"
