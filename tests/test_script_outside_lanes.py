"""scripts/outside_lanes.py: a drive's ticks outside the route's lanes are grouped into stretches ("episodes"),
each keyed by where it started, its side of the route and whether the car came back into its lanes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("outside_lanes", ROOT / "scripts" / "outside_lanes.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def test_stretches_outside_the_lanes_start_where_the_car_leaves_and_end_where_it_is_back():
    script = _script()
    ticks = [(1.0, "open", False, 0.1),
             (1.0, "junction", True, 2.5), (1.0, "near", True, 3.0),   # leaves in a junction, left, comes back
             (1.0, "open", False, 0.2),
             (2.0, "near", True, -2.2), (2.0, "open", True, -2.4)]      # leaves near one, right, never back
    found = script.episodes("r", ticks)
    assert [(e.start, e.side, e.came_back, e.distance_m) for e in found] == [
        ("junction", "left", True, 2.0), ("near", "right", False, 4.0)]
    rows = script.summary(found, long_m=3.0)
    assert rows[0] == (("near", "right", "until the route ends", "> 3 m"), 1, 4.0)  # most metres first
    assert rows[1] == (("junction", "left", "back in lane", "short"), 1, 2.0)
    assert script.episodes("r", [(1.0, "open", False, 0.0)] * 3) == []
