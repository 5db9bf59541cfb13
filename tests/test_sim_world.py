"""Embedded world, closed-loop API (contract C4): observations in the LMDrive rig, controls with CARLA's signs,
frames that agree with lad_drive.data.frames, and determinism under a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lad_drive.data.frames import gps_to_ego, lmdrive_lidar_to_ego
from lad_drive.sim import Control, EmbeddedWorld, ModuleSpec, Observation, RouteSpec, load_sim_config
from lad_drive.sim.vehicles import TrafficVehicle

SMALL = ["sensors.cameras.width=64", "sensors.cameras.height=48"]


def straight_route(length=80.0, lanes=2, density=0.0, weather=1) -> RouteSpec:
    piece = ModuleSpec("straight", {"length": length, "lanes": lanes, "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    return RouteSpec("test_straight", "tiny", (piece,), scene_seed=7, town_id=1, weather_id=weather,
                     traffic_density=density)


@pytest.fixture(scope="module")
def world():
    return EmbeddedWorld(load_sim_config(SMALL))


def place_vehicle(world, forward_m: float, right_m: float = 0.0, actor_id: int = 4242) -> TrafficVehicle:
    """A parked vehicle at (forward, right) of the ego, in the world and in every sensor."""
    h = float(world.ego.heading)
    fwd, right = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
    pos = world.ego.position + forward_m * fwd + right_m * right
    v = TrafficVehicle(world.road, pos, h, 0.0, target_speed=0.0, enable_lane_change=False)
    v.HEIGHT, v.actor_id, v.check_collisions = 1.6, actor_id, False
    world.road.vehicles.append(v)
    world.traffic.append(v)
    return v


def test_reset_gives_an_observation_in_the_lmdrive_rig(world):
    obs = world.reset(straight_route())
    assert isinstance(obs, Observation)
    assert set(obs.cameras) == {"front", "left", "right", "rear"}
    for image in obs.cameras.values():
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    for cloud in (obs.lidar, obs.lidar_odd):
        assert cloud.ndim == 2 and cloud.shape[1] == 4 and len(cloud) > 500
    # Route starts heading +x world = east: compass pi/2 (clockwise from north), GNSS = (north, east) = (-y, x).
    assert obs.compass == pytest.approx(math.pi / 2)
    assert obs.gps == pytest.approx((-world.ego.position[1], world.ego.position[0]))
    assert obs.tick == 0 and obs.speed == 0.0
    assert obs.instruction_text and 0 <= obs.instruction_id <= 64
    # The target point lies ahead on the route.
    ahead = gps_to_ego(np.array(obs.target_point), np.array(obs.gps), obs.compass)
    assert ahead[0] > 5.0 and abs(ahead[1]) < 1.0


def test_constant_control_drives_forward_and_positive_steer_turns_right(world):
    world.reset(straight_route())
    for _ in range(20):
        obs, done = world.step(Control(steer=0.0, throttle=0.6, brake=0.0))
    assert not done and obs.tick == 20
    assert 2.0 < obs.speed < 15.0
    start_gps, start_theta = np.array(obs.gps), obs.compass
    for _ in range(10):
        obs, _ = world.step(Control(steer=0.3, throttle=0.3))
    moved = gps_to_ego(np.array(obs.gps), start_gps, start_theta)
    assert moved[0] > 0 and moved[1] < -0.2, "CARLA steer > 0 turns right (negative y_left)"
    assert obs.compass > start_theta, "turning right increases the clockwise compass"
    for _ in range(30):
        obs, _ = world.step(Control(brake=1.0))
    assert obs.speed == 0.0, "brake stops the car and never reverses it"


def test_recorded_gnss_and_compass_reproduce_the_driven_path(world):
    """World displacement seen from the ego (x forward, y left) == frames.gps_to_ego of the GNSS it reports."""
    world.reset(straight_route(lanes=1))
    samples = []
    for t in range(40):
        obs, _ = world.step(Control(steer=0.25 * math.sin(t / 6.0), throttle=0.5))
        samples.append((world.ego.position.copy(), float(world.ego.heading), np.array(obs.gps), obs.compass))
    for (p0, h0, g0, c0), (p1, _, g1, _) in zip(samples[:-5], samples[5:]):
        d = p1 - p0
        x_fwd = d @ np.array([math.cos(h0), math.sin(h0)])
        y_left = -(d @ np.array([-math.sin(h0), math.cos(h0)]))  # world y points to the right of x
        assert gps_to_ego(g1, g0, c0) == pytest.approx(np.array([x_fwd, y_left]), abs=1e-6)


def test_lidar_sees_a_vehicle_ahead_in_the_lmdrive_sensor_frame(world):
    world.reset(straight_route(lanes=2))
    place_vehicle(world, forward_m=15.0)
    place_vehicle(world, forward_m=-12.0, right_m=3.5, actor_id=4343)
    obs, _ = world.step(Control(brake=1.0))
    front = lmdrive_lidar_to_ego(obs.lidar.astype(np.float32))
    rear = lmdrive_lidar_to_ego(obs.lidar_odd.astype(np.float32))
    assert front[:, 0].min() > -1.0 and rear[:, 0].max() < 1.0, "lidar = front half sweep, lidar_odd = rear half"
    ground = front[np.abs(front[:, 2] + 2.5) < 0.1]
    assert len(ground) > 200, "ground returns lie 2.5 m below the roof-mounted sensor"
    # Rear face of the box ahead: 15 - 2.3 (half length) - 1.3 (sensor mount) = 11.4 m in front of the sensor.
    hits = front[(np.abs(front[:, 0] - 11.4) < 0.3) & (np.abs(front[:, 1]) < 0.9) & (front[:, 2] > -2.4)]
    assert len(hits) >= 5 and hits[:, 2].max() < -0.8, "hits below the box top (1.6 m high)"
    # The car behind on the right appears behind (x < 0) and to the right (y < 0) in ego axes.
    behind = rear[(rear[:, 0] < -8.0) & (rear[:, 0] > -14.0) & (rear[:, 2] > -2.4)]
    assert len(behind) >= 3 and np.all(behind[:, 1] < 0)


def test_cameras_draw_the_vehicle_ahead_in_the_middle_of_the_front_view(world):
    world.reset(straight_route(weather=1))
    empty = world.step(Control(brake=1.0))[0].cameras["front"].astype(int)
    place_vehicle(world, forward_m=12.0)
    with_car = world.step(Control(brake=1.0))[0].cameras["front"].astype(int)
    diff = np.abs(with_car - empty).sum(axis=2) > 30
    cols = np.flatnonzero(diff.any(axis=0))
    assert len(cols) > 0 and abs(cols.mean() - 32) < 6, "the car is centred in the 64-px-wide front view"
    top = empty[: 48 // 2 - 2]
    assert np.abs(top - np.array(world.cfg.sensors.cameras.colours.sky)).max() <= 2, "sky above the horizon"


def test_same_route_same_seed_gives_identical_observations():
    from lad_drive.sim import load_suite

    cfg = load_sim_config(SMALL)
    route = load_suite("tiny", seed=3, cfg=cfg, num_routes=2)[1]
    runs = []
    for _ in range(2):
        world = EmbeddedWorld(cfg)
        obs = world.reset(route)
        for _ in range(25):
            obs, _ = world.step(world.expert_control())
        runs.append((obs, world.measurements()))
    (a, ma), (b, mb) = runs
    assert np.array_equal(a.lidar, b.lidar) and np.array_equal(a.cameras["front"], b.cameras["front"])
    assert ma == mb


def test_the_world_config_is_typed_a_misspelt_or_mistyped_key_names_itself():
    """conf/sim is merged onto lad_drive/schemas/sim.py: a wrong key fails at load time, not routes into a suite;
    a plain dict tree (a composed config, a worker's copy) is checked the same way when a world is built."""
    from omegaconf import OmegaConf

    from lad_drive.errors import ConfigError
    from lad_drive.sim.config import as_sim_config

    with pytest.raises(ConfigError, match=r"Key 'widht' not in 'Cameras' \(key sensors.cameras.widht\)"):
        load_sim_config(["sensors.cameras.widht=96"])
    with pytest.raises(ConfigError, match=r"could not be converted to Integer \(key sensors.cameras.width\)"):
        load_sim_config(["sensors.cameras.width=wide"])
    tree = OmegaConf.to_container(load_sim_config())
    tree["world"]["ego"]["max_sped_mps"] = 30.0
    with pytest.raises(ConfigError, match="max_sped_mps"):
        EmbeddedWorld(tree)
    assert as_sim_config({"sim": OmegaConf.to_container(load_sim_config(SMALL))}) == load_sim_config(SMALL)


def test_route_points_by_arc_length_clamp_at_both_ends(world):
    """``RoutePath.at`` (one arc length) and ``indices`` (many, for the expert's hazard check) name the same
    points: the first point at or beyond ``s``, the first or last point outside the route."""
    world.reset(straight_route())
    route = world.scene.route
    s = np.array([-5.0, 0.0, 0.3, 10.0, route.length, route.length + 50.0])
    assert route.indices(s).tolist() == [route.at(v) for v in s]
    assert route.at(-5.0) == 0 and route.at(route.length + 50.0) == len(route.s) - 1


@pytest.mark.parametrize("index", [0, 40, -30])
def test_left_offset_of_the_route_is_the_ego_frame_left(index):
    """RoutePath.left_offset (the scripts' side of the route) agrees with the ego frame's y (+ = left) of a car on
    the route point, heading along it: in the y-down world the driver's left is (sin h, −cos h)."""
    from lad_drive.data.frames import carla_world_to_gps, carla_yaw_to_compass
    from lad_drive.sim.config import as_sim_config, plain_config
    from lad_drive.sim.scene import build_scene
    from lad_drive.sim.suites import load_suite

    route = build_scene(load_suite("tiny", seed=1001)[0], plain_config(as_sim_config(None)).world.road).route
    i = index % len(route.points)
    here, h = route.points[i], float(route.heading[i])
    for d in ([0.0, -2.0], [1.5, 3.0], [-0.5, 0.7]):
        point = here + np.asarray(d)
        ego = gps_to_ego(np.array(carla_world_to_gps(*point)), np.array(carla_world_to_gps(*here)),
                         carla_yaw_to_compass(h))
        assert route.left_offset(point, i) == pytest.approx(float(ego[1]), abs=1e-6)
