"""The CARLA leaderboard-1.0 adapter without CARLA: sensor rig, sensor dict → Observation, plan → instructions.

CARLA sends cameras as BGRA, GNSS in degrees, the compass in the IMU's last value and one LiDAR half sweep per
20 Hz tick; the adapter must turn them into exactly what the embedded world hands the agent (RGB at the
recorded training size, LMDrive GNSS metres, lidar = this tick + lidar_odd = the previous tick).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from test_model_support import tiny_cfg

from lad_drive.agent import carla_adapter
from lad_drive.agent.carla_adapter import LADDriveCarlaAgent, get_entry_point
from lad_drive.agent.route_planning import RouteInstructionPlanner, RouteTargetPlanner, road_option_name
from lad_drive.config import CONF_DIR
from lad_drive.errors import ConfigError
from lad_drive.models import build_model
from lad_drive.sim.types import Control

SCALE = np.array([111324.60662786, 111319.490945])


def _plan(options_by_metre):
    """A straight route north, one point per metre: [({lat, lon, z}, RoadOption)]."""
    return [({"lat": m / SCALE[0], "lon": 0.0, "z": 0.0}, option) for m, option in enumerate(options_by_metre)]


def _sensor_data(tick: int, north_m: float, compass: float = 0.0):
    rng = np.random.default_rng(tick)
    data = {}
    for sensor_id, (h, w) in {"rgb_front": (900, 1200), "rgb_left": (300, 400), "rgb_right": (300, 400),
                              "rgb_rear": (300, 400)}.items():
        bgra = np.zeros((h, w, 4), dtype=np.uint8)
        bgra[..., 0] = 255  # pure blue in BGRA
        data[sensor_id] = (tick, bgra)
    data["lidar"] = (tick, rng.normal(0, 5, (100, 4)).astype(np.float32) + tick)
    data["gps"] = (tick, np.array([north_m / SCALE[0], 0.0, 0.0]))
    data["imu"] = (tick, np.array([0, 0, 9.8, 0, 0, 0, compass]))
    data["speed"] = (tick, {"speed": 3.0})
    return data


@pytest.fixture
def adapter():
    agent = LADDriveCarlaAgent("")
    agent.set_global_plan(_plan([4] * 40 + [1] * 20 + [4] * 40), None)
    return agent


def test_entry_point_and_lmdrive_sensor_rig(adapter):
    assert get_entry_point() == "LADDriveCarlaAgent"
    assert adapter.track.value == "SENSORS"
    sensors = {s["id"]: s for s in adapter.sensors()}
    assert set(sensors) == {"rgb_front", "rgb_left", "rgb_right", "rgb_rear", "lidar", "imu", "gps", "speed"}
    assert (sensors["rgb_front"]["width"], sensors["rgb_front"]["height"], sensors["rgb_front"]["fov"]) == (1200, 900, 100)
    assert [sensors[f"rgb_{v}"]["yaw"] for v in ("left", "right", "rear")] == [-60.0, 60.0, 180.0]
    assert (sensors["lidar"]["x"], sensors["lidar"]["z"], sensors["lidar"]["yaw"]) == (1.3, 2.5, -90.0)


def test_sensor_dict_becomes_the_embedded_worlds_observation(adapter):
    first = adapter.observation(_sensor_data(0, north_m=0.0, compass=float("nan")), timestamp=0.0)
    second = adapter.observation(_sensor_data(1, north_m=1.0), timestamp=0.05)
    # Cameras: BGRA -> RGB at the recorded training size (800x600) for every view.
    assert set(first.cameras) == {"front", "left", "right", "rear"}
    assert all(img.shape == (600, 800, 3) for img in first.cameras.values())
    assert first.cameras["front"][0, 0].tolist() == [0, 0, 255]
    # LiDAR: this tick's half sweep + the previous tick's as lidar_odd (the packer's lidar[t] + lidar_odd[t-1]).
    assert first.lidar_odd.shape == (0, 4)
    np.testing.assert_array_equal(second.lidar_odd, first.lidar)
    # GNSS degrees -> LMDrive metres; NaN compass at spawn -> 0.
    assert second.gps == pytest.approx((1.0, 0.0))
    assert first.compass == 0.0
    assert (first.tick, second.tick) == (0, 1)


def test_target_point_follows_the_route():
    planner = RouteTargetPlanner(np.stack([np.arange(100.0), np.zeros(100)], axis=1), 7.5, 25.0)
    assert planner.step([0.0, 0.0]).tolist() == [8.0, 0.0]  # points up to 7 m reached -> the next one
    assert planner.step([20.0, 0.0]).tolist() == [28.0, 0.0]
    assert planner.step([19.0, 0.0]).tolist() == [28.0, 0.0]  # never goes backwards


def test_instructions_announce_the_next_manoeuvre_and_hold_their_text():
    cfg = OmegaConf.load(CONF_DIR / "agent" / "carla.yaml").carla.instructions
    options = [4] * 40 + [1] * 20 + [4] * 40
    planner = RouteInstructionPlanner(options, np.arange(100.0), cfg)
    assert planner.current(0)[0] == 38  # Follow-02-s1: follow this route (manoeuvre 40 m away > 30 m)
    left_id, left_text = planner.current(15)
    assert left_id == 4 and planner.current(55) == (left_id, left_text)  # Turn-02-L, same text throughout
    assert planner.current(70)[0] == 38
    assert road_option_name(2) == "RIGHT" and road_option_name(-1) == "LANEFOLLOW"


def test_run_step_drives_the_agent_and_returns_a_control(adapter):
    torch.manual_seed(0)
    model = build_model(tiny_cfg())
    small = {"front_resize": [64, 48], "front_crop": 48, "side_resize": [48, 36], "side_crop": 32,
             "center_fraction": 0.16, "center_size": 32}
    adapter.cfg.preprocess.cameras = small
    adapter.cfg.controller.initial_brake_ticks = 1
    adapter.cfg.inference.autocast_bf16 = False
    from lad_drive.agent.loading import build_agent

    adapter.agent = build_agent(model, adapter.cfg, {"data": {"features": {"lidar_max_points": 128}}})
    controls = [adapter.run_step(_sensor_data(t, north_m=0.2 * t), timestamp=0.05 * t) for t in range(3)]
    expected_type = Control if carla_adapter.carla is None else carla_adapter.carla.VehicleControl
    assert all(isinstance(c, expected_type) for c in controls)
    assert controls[0].brake == 1.0
    assert adapter.agent.last.instruction  # the planner's rendered instruction reached the model


def test_missing_checkpoint_is_a_clear_config_error(adapter, monkeypatch):
    monkeypatch.delenv("LAD_AGENT_CKPT", raising=False)
    adapter.carla_cfg.checkpoint = None
    with pytest.raises(ConfigError, match="LAD_AGENT_CKPT"):
        adapter.load_model()
