"""LADDriveAgent end to end on a random-initialised tiny model: Observation in, CARLA-convention Control out.

What it guarantees: the first ticks brake, only the newest frame is encoded per tick (tokens are cached in the
buffer), only the newest frame goes through the Q-Former and the cached agent drives exactly as the uncached one,
an instruction change empties the history, diffusion noise is seeded per route, and a checkpoint whose
training setup does not match the agent config is refused with a clear error.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from test_model_support import tiny_cfg

from lad_drive.agent.config import load_agent_config
from lad_drive.agent.loading import build_agent
from lad_drive.errors import ConfigError
from lad_drive.models import build_model
from lad_drive.sim.types import Observation

SMALL_CAMERAS = {"front_resize": [64, 48], "front_crop": 48, "side_resize": [48, 36], "side_crop": 32,
                 "center_fraction": 0.25, "center_size": 32}
RUN_CFG = {"model": {"name": "lad_drive_tiny"}, "data": {"features": {"max_frames": 40, "lidar_max_points": 256}}}


@pytest.fixture(scope="module")
def tiny_model():
    torch.manual_seed(0)
    return build_model(tiny_cfg())


def _agent_cfg(**overrides):
    dotlist = [f"{k}={v}" for k, v in overrides.items()]
    cfg = load_agent_config(overrides=dotlist)
    cfg.preprocess.cameras = SMALL_CAMERAS
    cfg.inference.autocast_bf16 = False
    return cfg


def _observation(tick: int, instruction_id: int = 4, text: str = "turn left at the intersection") -> Observation:
    rng = np.random.default_rng(tick)
    cameras = {v: rng.integers(0, 255, (60, 80, 3), dtype=np.uint8) for v in ("front", "left", "right", "rear")}
    lidar = rng.normal(0, 10, (300, 4)).astype(np.float32)
    return Observation(cameras=cameras, lidar=lidar, lidar_odd=lidar[:100], speed=2.0, compass=0.1 * tick / 40,
                       gps=(0.2 * tick, 0.0), target_point=(30.0, 0.0), instruction_id=instruction_id,
                       instruction_args=[], instruction_text=text, tick=tick)


def test_agent_brakes_first_then_drives_from_its_trajectory(tiny_model):
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 3}), RUN_CFG)
    controls = [agent.step(_observation(t)) for t in range(6)]
    assert all(c.brake == 1.0 and c.throttle == 0.0 for c in controls[:3])
    last = agent.last
    assert last.trajectory.shape == (5, 2) and last.modes.shape[1:] == (5, 2)
    assert last.action_probs.shape == (6,) and last.action_probs.sum() == pytest.approx(1.0, abs=1e-4)
    # The control is the PID law applied to the selected trajectory (CARLA steer sign, within limits).
    assert -1.0 <= controls[-1].steer <= 1.0 and 0.0 <= controls[-1].throttle <= 0.75
    assert controls[-1].brake == last.decision.brake


def test_bf16_decoder_option_keeps_float32_outputs_and_bad_dtypes_are_refused():
    model = build_model(tiny_cfg())  # the agent casts its model's heads
    agent = build_agent(model, _agent_cfg(**{"inference.decoder_dtype": "bfloat16",
                                             "controller.initial_brake_ticks": 0}), RUN_CFG)
    decoder = model.diffusion_decoder
    assert decoder.layers[0].ffn[0].weight.dtype == torch.bfloat16  # per-mode GEMMs in bf16
    assert decoder.bottleneck.net[0].weight.dtype == torch.float32  # per-frame mat-vecs stay fp32 (head_dtype)
    assert next(model.action_decoder.parameters()).dtype == torch.float32
    assert next(model.llm.parameters()).dtype == torch.float32  # the backbone is never touched
    for t in range(3):
        agent.step(_observation(t))
    assert agent.last.trajectory.dtype == np.float32 and np.isfinite(agent.last.modes).all()
    for key in ("decoder_dtype", "head_dtype"):
        with pytest.raises(ConfigError, match=key):
            build_agent(model, _agent_cfg(**{f"inference.{key}": "float16"}), RUN_CFG)


def test_only_the_newest_frame_is_encoded_each_tick(tiny_model, monkeypatch):
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0}), RUN_CFG)
    encoded, predicted = [], []
    original_encode, original_predict = tiny_model.encode_frames, tiny_model.predict
    monkeypatch.setattr(tiny_model, "encode_frames", lambda f: encoded.append(
        f["rgb_front"].shape[1] if "vision_tokens" not in f else "cached") or original_encode(f))
    monkeypatch.setattr(tiny_model, "predict", lambda f, generator=None, last_frame_only=False: predicted.append(
        (f["vision_tokens"].shape[1], "rgb_front" in f)) or original_predict(f, generator=generator, last_frame_only=last_frame_only))
    for t in range(8):  # 20 Hz ticks: frames committed every 4th tick (0.2 s) + the newest tick
        agent.step(_observation(t))
    assert [n for n in encoded if n != "cached"] == [1] * 8  # one camera frame per tick, never the history
    assert [n for n, _ in predicted] == [1, 2, 2, 2, 2, 3, 3, 3]
    assert not any(has_images for _, has_images in predicted)


@pytest.mark.parametrize("reset_on_change", [True, False])
def test_cached_frame_queries_drive_exactly_as_the_uncached_window(tiny_model, reset_on_change):
    """The per-frame Q-Former cache (``inference.cache_frame_queries``) is exact: over ticks that fill, trim
    (3-frame window) and, at tick 9, change the instruction (history reset, or kept and re-queried), the cached
    agent's waypoints, modes, mode scores and p̂ equal those of the agent that runs the Q-Former over the whole
    window every tick, and its Q-Former sees one frame per tick."""
    def drive(cache: bool):
        cfg = _agent_cfg(**{"controller.initial_brake_ticks": 0, "inference.cache_frame_queries": cache,
                            "buffer.max_frames": 3, "buffer.reset_on_instruction_change": reset_on_change})
        agent = build_agent(copy.deepcopy(tiny_model), cfg, RUN_CFG)
        seen: list[int] = []
        agent.model.qformer.register_forward_hook(lambda mod, args, out: seen.append(args[0].shape[0]))
        ticks = []
        for t in range(20):
            obs = _observation(t) if t < 9 else _observation(t, instruction_id=5, text="turn right at the intersection")
            agent.step(obs)
            last = agent.last
            ticks.append((len(agent.buffer), last.trajectory, last.modes, last.mode_scores, last.action_probs))
        return ticks, seen

    cached, cached_calls = drive(True)
    uncached, uncached_calls = drive(False)
    assert [t[0] for t in cached] == [t[0] for t in uncached] and max(t[0] for t in cached) == 3
    for ours, theirs in zip(cached, uncached):
        for a, b in zip(ours[1:], theirs[1:]):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
    # One Q-Former frame per tick (plus, when the history survives the change, one re-query of the kept frames).
    assert cached_calls == [1] * 9 + ([] if reset_on_change else [3]) + [1] * 11
    assert sum(uncached_calls) == sum(t[0] for t in uncached)  # the whole window, every tick


def test_instruction_change_resets_the_history(tiny_model):
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0, "inference.tick_s": 0.1}),
                        RUN_CFG)
    for t in range(6):  # 10 Hz ticks: committed at ticks 0, 2, 4 + the provisional tick 5
        agent.step(_observation(t))
    assert len(agent.buffer) == 4
    agent.step(_observation(6, instruction_id=5, text="turn right at the intersection"))
    assert agent.last.reset and len(agent.buffer) == 1


def test_diffusion_noise_is_seeded_per_route(tiny_model):
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0}), RUN_CFG)

    def drive(seed):
        agent.reset(seed)
        return [agent.step(_observation(t)) and agent.last.trajectory.copy() for t in range(3)]

    first, again, other = drive(7), drive(7), drive(8)
    assert agent.noise_seed == 8
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other))


@pytest.mark.parametrize(
    "override, message",
    [
        ({"buffer.max_frames": 60}, "exceeds the checkpoint's data.max_frames=40"),
        ({"buffer.frame_interval_s": 0.1}, "frame_interval_s=0.1 differs"),
        ({"expect.model_name": "lad_drive_paper"}, "checkpoint holds 'lad_drive_tiny'"),
        ({"controller.waypoint_dt_s": 0.25}, "waypoint_dt_s=0.25"),
    ],
)
def test_a_checkpoint_that_does_not_match_the_agent_config_is_refused(tiny_model, override, message):
    with pytest.raises(ConfigError, match=message):
        build_agent(tiny_model, _agent_cfg(**override), RUN_CFG)


def test_missing_camera_sizes_name_the_config_key(tiny_model):
    cfg = _agent_cfg()
    cfg.preprocess.cameras = None
    with pytest.raises(ConfigError, match="agent.preprocess.cameras"):
        build_agent(tiny_model, cfg, RUN_CFG)


def test_default_history_is_the_checkpoints_training_window(tiny_model):
    # conf/agent/default.yaml leaves buffer.max_frames null: the agent keeps as many frames as training clips had.
    assert load_agent_config().buffer.max_frames is None
    run_cfg = {"model": {"name": "lad_drive_tiny"}, "data": {"features": {"max_frames": 12, "lidar_max_points": 256}}}
    assert build_agent(tiny_model, _agent_cfg(), run_cfg).buffer.max_frames == 12
    assert build_agent(tiny_model, _agent_cfg(), RUN_CFG).buffer.max_frames == 40
    with pytest.raises(ConfigError, match="max_frames"):
        build_agent(tiny_model, _agent_cfg(**{"buffer.max_frames": 20}), run_cfg)


def test_the_agent_drives_the_highest_confidence_mode_of_each_tick(tiny_model):
    """The paper's per-tick argmax: the driven trajectory is the newest frame's best-scored mode."""
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0}), RUN_CFG)
    for t in range(3):
        agent.step(_observation(t))
        np.testing.assert_array_equal(agent.last.trajectory, agent.last.modes[int(np.argmax(agent.last.mode_scores))])


def test_the_safety_brake_stops_the_car_and_leaves_the_steer_to_the_plan(tiny_model):
    """``agent.safety_brake`` (off by default): an obstacle in the selected trajectory's corridor means a full
    brake and no throttle; the steer is the control law's, as without the guard."""
    from lad_drive.agent.safety_brake import SafetyBrake

    free = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 1}), RUN_CFG)
    guarded = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 1,
                                                    "safety_brake.enabled": True}), RUN_CFG)
    assert free.safety_brake.enabled is False and guarded.safety_brake.enabled is True
    guarded.safety_brake = type("Blocked", (SafetyBrake,), {"obstacle_ahead": lambda self, *a: True}).from_config(
        {"enabled": True})
    for t in range(3):
        plain, braked = free.step(_observation(t)), guarded.step(_observation(t))
    assert guarded.last.safety_brake and not free.last.safety_brake
    assert braked.brake == 1.0 and braked.throttle == 0.0 and braked.steer == pytest.approx(plain.steer)


def test_kerb_avoidance_drives_the_most_confident_mode_whose_corridor_is_clear(tiny_model):
    """``agent.kerb_avoidance`` (off by default): when the chosen mode's corridor holds kerb-high returns, the car
    drives the most confident mode that is clear of them (and of the brake's obstacles); the brake still wins."""
    from lad_drive.agent.safety_brake import SafetyBrake

    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0,
                                                  "kerb_avoidance.enabled": True}), RUN_CFG)
    assert agent.kerb_avoidance.enabled and agent.kerb_avoidance.max_height_m <= agent.safety_brake.min_height_m
    agent.reset(7)
    agent.step(_observation(0))
    best = int(np.argmax(agent.last.mode_scores))
    blocked = agent.last.modes[best].copy()  # this tick's modes are drawn again from the same seed below
    kerb = type("KerbAt", (SafetyBrake,), {"obstacle_ahead": lambda self, cloud, trajectory, speed:
                                           bool(np.array_equal(trajectory, blocked))})
    agent.kerb_avoidance = kerb.from_config({"enabled": True}, "kerb_avoidance")
    agent.reset(7)
    agent.step(_observation(0))
    scores = agent.last.mode_scores.copy()
    scores[best] = -np.inf
    assert agent.last.kerb_avoided
    np.testing.assert_array_equal(agent.last.trajectory, agent.last.modes[int(np.argmax(scores))])
