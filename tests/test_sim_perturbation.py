"""Recovery demonstrations: seeded steering pulses while the expert records, and the supervision they remove.

Contract: a pulse is not a demonstration, so every waypoint whose way from frame t passed a perturbed tick (and
that frame's lateral label) carries no supervision; the frames after the pulse keep theirs (the expert steering
back is the point). The closed-loop expert row never perturbs (only ``lad-data synth`` reads the schedule).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from data_tools.cli import main as lad_data
from data_tools.samples import perturbation_shaped
from lad_drive.errors import ConfigError
from lad_drive.sim.perturbation import SteeringPerturbation

CFG = {"enabled": True, "start_after_s": 1.0, "interval_s": [2.0, 3.0], "duration_s": [0.6, 1.0],
       "steer": [0.1, 0.3], "max_route_s": 60.0}


def test_schedule_is_seeded_and_triangular():
    a, b = SteeringPerturbation(CFG, 0.1, seed=3), SteeringPerturbation(CFG, 0.1, seed=3)
    offsets = np.array([a.offset(t) for t in range(600)])
    assert np.array_equal(offsets, [b.offset(t) for t in range(600)]), "same seed, same pulses"
    assert not np.array_equal(offsets, [SteeringPerturbation(CFG, 0.1, seed=4).offset(t) for t in range(600)])
    assert np.all(offsets[:30] == 0), "nothing before start_after_s + one interval"
    active = offsets != 0
    assert np.array_equal(active, [a.active(t) for t in range(600)])
    assert 0.15 < active.mean() < 0.45, "pulses of 0.6-1.0 s every 2-3 s"
    assert np.abs(offsets).max() <= 0.3
    # One pulse rises and falls (continuous steering): its peak is inside, its ends are the smallest values.
    start = int(np.flatnonzero(active)[0])
    end = start + int(np.argmin(active[start:]))
    pulse = np.abs(offsets[start:end])
    assert pulse.argmax() not in (0, len(pulse) - 1) and pulse[0] < pulse.max() / 2


def test_disabled_schedule_never_perturbs():
    off = SteeringPerturbation({**CFG, "enabled": False}, 0.1, seed=3)
    assert not off.enabled and all(off.offset(t) == 0.0 for t in range(600))


def test_modes_add_to_or_replace_the_expert_steer():
    """``add`` keeps the expert steering under the pulse (it counters it at once); ``replace`` switches the expert off
    while the pulse lasts, so the car really drifts before it recovers."""
    add, replace = SteeringPerturbation(CFG, 0.1, seed=3), SteeringPerturbation({**CFG, "mode": "replace"}, 0.1, seed=3)
    tick = int(np.flatnonzero([add.active(t) for t in range(600)])[0]) + 2
    offset = add.offset(tick)
    assert add.steer(0.05, tick) == (pytest.approx(0.05 + offset), True)
    assert replace.steer(0.05, tick) == (pytest.approx(offset), True)
    assert replace.steer(0.05, 0) == (0.05, False) and add.steer(0.05, 0) == (0.05, False)
    with pytest.raises(ConfigError, match="perturbation.mode"):
        SteeringPerturbation({**CFG, "mode": "swap"}, 0.1, seed=0)


@pytest.mark.parametrize("key, value", [("interval_s", [3.0, 2.0]), ("duration_s", [0.0, 1.0]), ("steer", 0.2)])
def test_bad_ranges_name_the_key(key, value):
    with pytest.raises(ConfigError, match=f"perturbation.{key}"):
        SteeringPerturbation({**CFG, key: value}, 0.1, seed=0)


def test_shaped_waypoints_hand_computed():
    """Waypoint k of frame t (t + 5k + 5 ticks ahead) is shaped iff a perturbed tick lies in [t, t + offset_k)."""
    perturbed = np.zeros(60, bool)
    perturbed[20:23] = True
    shaped = perturbation_shaped(perturbed, np.array([0, 10, 15, 20, 22, 23, 40]))
    assert shaped.tolist() == [
        [False, False, False, False, True],   # t=0: only the 25-tick waypoint passes tick 20
        [False, False, True, True, True],     # t=10: offsets 15, 20, 25 reach ticks 20-22
        [False, True, True, True, True],      # t=15: [15, 20) misses the pulse, [15, 25) holds it
        [True] * 5,                           # t=20: the frame itself is perturbed
        [True] * 5,                           # t=22: the last perturbed tick
        [False] * 5,                          # t=23: after the pulse: the expert's way back is supervised
        [False] * 5,
    ]


@pytest.fixture(scope="module")
def perturbed_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("perturbed") / "routes"
    small = ["--suite", "tiny", "--set", "sensors.cameras.width=64", "--set", "sensors.cameras.height=48",
             "--set", "recorder.preview_routes=0", "--set", "recorder.perturbation.enabled=true",
             "--set", "recorder.perturbation.interval_s=[2.0,3.0]"]
    assert lad_data(["synth", str(root), "--routes", "2", "--seed", "5", "--workers", "1", "--no-progress",
                     *small]) == 0
    return root


def test_synth_flags_perturbed_ticks_and_packing_drops_their_supervision(perturbed_dataset, tmp_path):
    name = (perturbed_dataset / "dataset_index.txt").read_text().split()[0]
    ms = json.loads((perturbed_dataset / name / "measurements_all.json").read_text())
    flags = np.array([bool(m.get("perturbed")) for m in ms])
    assert 0 < flags.mean() < 0.6
    steer = np.array([m["steer"] for m in ms])
    assert np.abs(steer[flags]).mean() > np.abs(steer[~flags]).mean(), "the recorded control carries the pulse"

    out = tmp_path / "shards"
    assert lad_data(["pack", str(perturbed_dataset), str(out), "--config", "embedded", "--no-progress"]) == 0
    from lad_drive.data.reader import read_clips

    clips = list(read_clips(sorted(str(p) for p in out.glob("*.tar")), decode=False))
    assert clips
    checked = 0
    for clip in clips:
        route = json.loads((perturbed_dataset / clip["route"].split("/")[-1] / "measurements_all.json").read_text())
        route_flags = np.array([bool(m.get("perturbed")) for m in route])
        frames = np.asarray(clip["frame_ids"])
        expected = perturbation_shaped(route_flags, frames)
        tail = frames[:, None] + np.array([5, 10, 15, 20, 25])[None] <= len(route_flags) - 1
        assert np.array_equal(clip["waypoint_mask"], tail & ~expected)
        assert np.all(clip["lateral_action"][expected.any(axis=1)] == -1)
        checked += int(expected.any())
    assert checked > 0, "some clip holds a pulse"


def test_label_agreement_leaves_out_the_frames_a_pulse_shaped(perturbed_dataset, tmp_path):
    """`lad-data label` measures the labeller only where the shards carry a label."""
    from data_tools.labeling import LabelingConfig
    from data_tools.route_labels import agreement_table, label_routes

    summary = label_routes(perturbed_dataset, tmp_path / "labels", LabelingConfig(), progress=False)
    plan = summary["agreement_with_plan"]
    assert plan["frames_without_label"] > 0
    assert plan["geometric"]["frames"] <= summary["frames"] - plan["frames_without_label"]  # (and no plan: -)
    assert "carry no label" in agreement_table(summary)
