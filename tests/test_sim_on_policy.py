"""On-policy demonstrations (DAgger-style): the learner drives stretches of a route, the expert the rest.

Contract: the ticks the learner drives are flagged ``perturbed`` (packing drops the supervision their futures
shape, exactly as for recovery pulses), the expert drives every other tick from wherever the learner left the
car, the schedule is seeded per route, and the aggregate root keeps the expert's routes next to the new ones.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from data_tools.samples import perturbation_shaped
from lad_drive.errors import ConfigError
from lad_drive.sim.on_policy import TakeoverSchedule, drive_on_policy, merge_side_files
from lad_drive.sim.types import Control

SCHEDULE = {"agent_s": [1.0, 2.0], "expert_s": [2.0, 3.0], "start_after_s": 1.0, "max_route_s": 60.0}


def test_schedule_is_seeded_and_alternates():
    a, b = TakeoverSchedule(SCHEDULE, 0.1, seed=3), TakeoverSchedule(SCHEDULE, 0.1, seed=3)
    drives = np.array([a.agent_drives(t) for t in range(600)])
    assert np.array_equal(drives, [b.agent_drives(t) for t in range(600)]), "same seed, same stretches"
    assert not np.array_equal(drives, [TakeoverSchedule(SCHEDULE, 0.1, seed=4).agent_drives(t) for t in range(600)])
    assert not drives[:10].any() and drives[10], "the first learner stretch starts at start_after_s"
    assert 0.25 < drives.mean() < 0.5, "stretches of 1-2 s, then 2-3 s of the expert"
    starts = np.flatnonzero(np.diff(drives.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(drives.astype(int)) == -1) + 1
    assert np.all((ends - starts[: len(ends)] >= 10) & (ends - starts[: len(ends)] <= 20))


@pytest.mark.parametrize("key, value", [("agent_s", [2.0, 1.0]), ("expert_s", [0.0, 1.0])])
def test_bad_ranges_name_the_key(key, value):
    with pytest.raises(ConfigError, match=key):
        TakeoverSchedule({**SCHEDULE, key: value}, 0.1, seed=0)


class SteerLeft:
    """A stand-in learner that always steers left: its stretches must move the car, the expert's bring it back."""

    def reset(self, seed=None):
        self.ticks = 0

    def step(self, obs, timestamp=None):
        self.ticks += 1
        return Control(steer=-0.4, throttle=0.5, brake=0.0)


def test_learner_drives_its_stretches_and_they_lose_their_supervision(tmp_path):
    from lad_drive.sim import EmbeddedWorld, load_suite
    from lad_drive.sim.config import load_sim_config

    cfg = load_sim_config()
    cfg.world.max_ticks_factor = 0.05  # a short piece of the route is enough
    spec = load_suite("tiny", 0, cfg)[0]
    world, learner = EmbeddedWorld(cfg), SteerLeft()
    result = drive_on_policy(learner, world, spec, tmp_path, cfg, seed=0, index=0,
                             schedule={**SCHEDULE, "agent_s": [1.0, 1.0], "expert_s": [2.0, 2.0]})
    measurements = json.loads((tmp_path / result["name"] / "measurements_all.json").read_text())
    flags = np.array([m["perturbed"] for m in measurements])
    schedule = TakeoverSchedule({**SCHEDULE, "agent_s": [1.0, 1.0], "expert_s": [2.0, 2.0]}, world.tick_s,
                                result["schedule_seed"])
    assert np.array_equal(flags, [schedule.agent_drives(t) for t in range(len(flags))])
    assert learner.ticks == len(flags), "the learner sees every tick (its history stays whole)"
    assert result["agent_share"] == pytest.approx(flags.mean())
    # the control a tick drives is recorded with the next tick's measurements (LMDrive's ``steer``)
    steer = np.array([m["steer"] for m in measurements])
    assert np.all(steer[1:][flags[:-1]] == pytest.approx(-0.4))
    assert np.any(steer[1:][~flags[:-1]] != pytest.approx(-0.4)), "the expert drives the other ticks"
    shaped = perturbation_shaped(flags, np.arange(len(flags)))
    assert shaped[flags].all(), "a learner tick's own future is never a demonstration"
    assert not shaped[~flags].all(), "the expert's ticks right after a takeover keep their supervision"


def test_aggregate_root_lists_the_base_routes_then_the_new_ones(tmp_path):
    base, root = tmp_path / "base", tmp_path / "root"
    base.mkdir()
    root.mkdir()
    (base / "navigation_instruction_list.txt").write_text(json.dumps({"route_path": "routes_a"}) + "\n")
    (base / "notice_instruction_list.json").write_text(json.dumps({"routes_a": [{"frame_id": 3}]}))
    (base / "dataset_index.txt").write_text("routes_a 40\n")
    new = [{"name": "routes_b", "keep": True, "num_frames": 50, "navigation": [{"route_path": "routes_b"}],
            "notices": []},
           {"name": "routes_c", "keep": False, "num_frames": 10, "navigation": [{"route_path": "routes_c"}],
            "notices": []}]
    merge_side_files(root, base, new)
    assert (root / "dataset_index.txt").read_text() == "routes_a 40\nroutes_b 50\n"
    lines = (root / "navigation_instruction_list.txt").read_text().splitlines()
    assert [json.loads(line)["route_path"] for line in lines] == ["routes_a", "routes_b"]
    assert json.loads((root / "notice_instruction_list.json").read_text()) == {"routes_a": [{"frame_id": 3}]}
