"""scripts/infraction_sites.py: every collision of a results file is placed at its nearest route point (the route
rebuilt from the record's id), with the side of the route it happened on."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "safety_brake" / "seed42" / "token_tiny_seed1005.json"


def _script():
    spec = importlib.util.spec_from_file_location("infraction_sites", ROOT / "scripts" / "infraction_sites.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_collision_of_a_results_file_gets_a_site():
    rows = _script().collision_sites([str(RESULTS)])
    records = json.loads(RESULTS.read_text())["_checkpoint"]["records"]
    for kind in ("collisions_layout", "collisions_vehicle"):
        assert sum(r["kind"] == kind for r in rows) == sum(len(rec["infractions"][kind]) for rec in records)
    assert rows and all(r["distance_m"] >= abs(r["side_m"]) - 1e-9 for r in rows)  # the side is a component
    assert all(1 <= r["option"] <= 6 and 0.0 <= r["route_fraction"] <= 1.0 for r in rows)
