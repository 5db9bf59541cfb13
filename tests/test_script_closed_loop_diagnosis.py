"""scripts/closed_loop_diagnosis.py's ``own_lanes`` selection: a waypoint counts as on the car's lanes when it lies
on a junction or on a lane that runs within 90° of the car's heading — the oncoming lanes, which ``on_road``
allows, are vetoed, and so is everything off the road."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
from test_sim_world import SMALL, straight_route

from lad_drive.sim import EmbeddedWorld, load_sim_config

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("closed_loop_diagnosis", ROOT / "scripts" / "closed_loop_diagnosis.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_own_lanes_are_the_lanes_running_the_cars_way():
    script = _script()
    world = EmbeddedWorld(load_sim_config(SMALL))
    world.reset(straight_route(lanes=2))  # two lanes the car's way and one oncoming (the piece's default)
    heading = np.array([math.cos(world.ego.heading), math.sin(world.ego.heading)])
    lanes = [(sl.polyline[len(sl.polyline) // 2], float(np.dot(sl.polyline[-1] - sl.polyline[0], heading)))
             for sl in world.scene.lanes]
    assert any(d > 0 for _, d in lanes) and any(d < 0 for _, d in lanes), "the straight piece has both directions"
    middles = np.stack([p for p, _ in lanes])
    assert script.on_own_lanes(world, middles).tolist() == [d > 0 for _, d in lanes]
    left = np.array([heading[1], -heading[0]])  # the driver's left in the y-down world
    assert script.on_own_lanes(world, world.ego.position + 10.0 * heading).tolist() == [True]
    assert script.on_own_lanes(world, world.ego.position + 50.0 * left).tolist() == [False], "off the road"
    assert bool(world.raster.lookup(world.raster.drivable, middles).all()), "on_road allows every one of them"

