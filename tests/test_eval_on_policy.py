"""On-policy demonstrations (DAgger-style, lad_drive/eval/on_policy.py): the learner drives until the car is a little
off its route, then the expert drives a few seconds from there and hands back.

Contract: the ticks the learner drives are flagged ``perturbed`` (packing drops the supervision their futures
shape), a takeover starts the moment the car is ``trigger_m`` off its route or ``trigger_deg`` off the route's
heading and lasts ``expert_s`` (seeded per route), the expert drives the route's first ``start_after_s``, and the
aggregate root keeps the round before's routes next to the new ones without touching that root's files.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from data_tools.samples import perturbation_shaped
from lad_drive.errors import ConfigError
from lad_drive.eval.on_policy import DeviationTakeover, drive_on_policy, merge_side_files
from lad_drive.sim.types import Control

SCHEDULE = {"expert_s": [1.0, 1.0], "start_after_s": 0.5, "trigger_m": 0.8, "trigger_deg": 20.0,
            "search_window_m": 25.0}


class StraightRoute:
    """The x axis: the car's distance off the route is |y|, the route's heading 0."""

    heading = np.zeros(1)

    def project(self, position, s_hint, window):
        return float(position[0]), abs(float(position[1]))

    def at(self, s):
        return 0


def fake_world(tick, y=0.0, heading_deg=0.0):
    ego = SimpleNamespace(position=(5.0, y), heading=np.deg2rad(heading_deg))
    return SimpleNamespace(tick=tick, ego=ego, progress=5.0, scene=SimpleNamespace(route=StraightRoute()))


def test_the_expert_takes_over_on_distance_or_heading_for_its_stretch():
    takeover = DeviationTakeover(SCHEDULE, tick_s=0.1, seed=0)
    assert not takeover.agent_drives_now(fake_world(4)), "the expert drives the first start_after_s"
    assert takeover.agent_drives_now(fake_world(5, y=0.79, heading_deg=19.0)), "near the route: the learner drives"
    assert not takeover.agent_drives_now(fake_world(6, y=0.81)), "0.8 m off: the expert takes over"
    assert takeover.takeovers == 1
    assert not any(takeover.agent_drives_now(fake_world(t)) for t in range(7, 16)), "for expert_s = 1 s (10 ticks)"
    assert takeover.agent_drives_now(fake_world(16)), "then hands back"
    assert not takeover.agent_drives_now(fake_world(17, heading_deg=-21.0)), "20° off the route's heading"
    assert takeover.takeovers == 2


def test_stretch_lengths_are_seeded_per_route():
    def stretches(seed):
        takeover = DeviationTakeover({**SCHEDULE, "expert_s": [1.0, 3.0]}, tick_s=0.1, seed=seed)
        return [takeover.agent_drives_now(fake_world(t, y=2.0 if t % 40 == 10 else 0.0)) for t in range(400)]

    assert stretches(3) == stretches(3)
    assert stretches(3) != stretches(4)


def test_a_bad_expert_range_names_the_key():
    with pytest.raises(ConfigError, match="expert_s"):
        DeviationTakeover({**SCHEDULE, "expert_s": [2.0, 1.0]}, 0.1, seed=0)


class SteerLeft:
    """A stand-in learner that always steers left: it leaves the route, the expert brings the car back."""

    def reset(self, seed=None):
        self.ticks = 0

    def step(self, obs, timestamp=None):
        self.ticks += 1
        return Control(steer=-0.4, throttle=0.5, brake=0.0)


def test_shaped_waypoints_hand_computed():
    """Waypoint k of frame t (t + 5k + 5 ticks ahead) is shaped iff a learner tick lies in [t, t + offset_k)."""
    perturbed = np.zeros(60, bool)
    perturbed[20:23] = True
    shaped = perturbation_shaped(perturbed, np.array([0, 10, 15, 20, 22, 23, 40]))
    assert shaped.tolist() == [
        [False, False, False, False, True],   # t=0: only the 25-tick waypoint passes tick 20
        [False, False, True, True, True],     # t=10: offsets 15, 20, 25 reach ticks 20-22
        [False, True, True, True, True],      # t=15: [15, 20) misses the learner, [15, 25) holds it
        [True] * 5,                           # t=20: the learner drives the frame itself
        [True] * 5,                           # t=22: its last tick
        [False] * 5,                          # t=23: the expert's way back is supervised
        [False] * 5,
    ]


@pytest.fixture(scope="module")
def on_policy_root(tmp_path_factory):
    """One short on-policy drive of a left-steering learner, written as a dataset root (side files included)."""
    from lad_drive.sim import EmbeddedWorld, load_suite
    from lad_drive.sim.config import load_sim_config

    root = tmp_path_factory.mktemp("on_policy") / "routes"
    root.mkdir()
    cfg = load_sim_config()
    cfg.world.max_ticks_factor = 0.1  # a short piece of the route is enough
    cfg.sensors.cameras.width, cfg.sensors.cameras.height = 64, 48
    spec = load_suite("tiny", 0, cfg)[0]
    world, learner = EmbeddedWorld(cfg), SteerLeft()
    result = drive_on_policy(learner, world, spec, root, cfg, seed=0, index=0, schedule=SCHEDULE)
    merge_side_files(root, None, [result])
    return root, result, learner, world.tick_s


def test_learner_drives_until_it_deviates_and_its_ticks_lose_their_supervision(on_policy_root):
    root, result, learner, tick_s = on_policy_root
    measurements = json.loads((root / result["name"] / "measurements_all.json").read_text())
    flags = np.array([m["perturbed"] for m in measurements])
    start, expert_ticks = round(0.5 / tick_s), round(1.0 / tick_s)
    assert not flags[:start].any() and flags[start], "the expert drives the first start_after_s, then the learner"
    assert result["takeovers"] >= 2, "steering left leaves the route again and again"
    handbacks = np.flatnonzero(np.diff(flags.astype(int)) == -1) + 1
    returns = np.flatnonzero(np.diff(flags.astype(int)) == 1) + 1
    assert len(handbacks) == result["takeovers"] or len(handbacks) == result["takeovers"] - 1
    assert all(r - h == expert_ticks for h, r in zip(handbacks, returns[1:], strict=False)), "expert stretches of 1 s"
    assert learner.ticks == len(flags), "the learner sees every tick (its history stays whole)"
    assert result["agent_share"] == pytest.approx(flags.mean())
    # the control a tick drives is recorded with the next tick's measurements (LMDrive's ``steer``)
    steer = np.array([m["steer"] for m in measurements])
    assert np.all(steer[1:][flags[:-1]] == pytest.approx(-0.4))
    assert np.any(steer[1:][~flags[:-1]] != pytest.approx(-0.4)), "the expert drives the other ticks"
    shaped = perturbation_shaped(flags, np.arange(len(flags)))
    assert shaped[flags].all(), "a learner tick's own future is never a demonstration"
    assert not shaped[~flags].all(), "the expert's ticks right after a takeover keep their supervision"


def test_packing_drops_the_supervision_the_learner_shaped(on_policy_root, tmp_path):
    from data_tools.cli import main as lad_data
    from lad_drive.data.reader import read_clips

    root, result, _, _ = on_policy_root
    assert result["keep"]
    out = tmp_path / "shards"
    assert lad_data(["pack", str(root), str(out), "--config", "embedded", "--no-progress"]) == 0
    flags = np.array([m["perturbed"] for m in json.loads((root / result["name"] / "measurements_all.json").read_text())])
    clips = list(read_clips(sorted(str(p) for p in out.glob("*.tar")), decode=False))
    assert clips
    checked = 0
    for clip in clips:
        frames = np.asarray(clip["frame_ids"])
        expected = perturbation_shaped(flags, frames)
        tail = frames[:, None] + np.array([5, 10, 15, 20, 25])[None] <= len(flags) - 1
        assert np.array_equal(clip["waypoint_mask"], tail & ~expected)
        assert np.all(clip["lateral_action"][expected.any(axis=1)] == -1)
        checked += int(expected.any())
    assert checked > 0, "some clip holds learner ticks"


def test_aggregate_root_lists_the_base_routes_then_the_new_ones_and_leaves_base_alone(tmp_path):
    base, root = tmp_path / "base", tmp_path / "root"
    base.mkdir()
    root.mkdir()
    (base / "navigation_instruction_list.txt").write_text(json.dumps({"route_path": "routes_a"}) + "\n")
    (base / "notice_instruction_list.json").write_text(json.dumps({"routes_a": [{"frame_id": 3}]}))
    (base / "dataset_index.txt").write_text("routes_a 40\n")
    for path in base.iterdir():  # the collector hard-links the base root's files into the aggregate
        (root / path.name).hardlink_to(path)
    new = [{"name": "routes_b", "keep": True, "num_frames": 50, "navigation": [{"route_path": "routes_b"}],
            "notices": []},
           {"name": "routes_c", "keep": False, "num_frames": 10, "navigation": [{"route_path": "routes_c"}],
            "notices": []}]
    merge_side_files(root, base, new)
    assert (root / "dataset_index.txt").read_text() == "routes_a 40\nroutes_b 50\n"
    lines = (root / "navigation_instruction_list.txt").read_text().splitlines()
    assert [json.loads(line)["route_path"] for line in lines] == ["routes_a", "routes_b"]
    assert json.loads((root / "notice_instruction_list.json").read_text()) == {"routes_a": [{"frame_id": 3}]}
    assert (base / "dataset_index.txt").read_text() == "routes_a 40\n", "the round before's root is unchanged"
