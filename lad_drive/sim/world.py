"""``EmbeddedWorld``: the closed-loop world of contract C4 on highway-env, plus the privileged hooks the recorder uses.

One ``step`` = one world tick = ``substeps_per_tick`` physics steps (0.1 s by default, LMDrive's saved 10 Hz).
Coordinates: CARLA world (x, y, yaw) = highway-env (x, y, heading); GNSS and compass go through
``lad_drive.data.frames`` exactly like real LMDrive data.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.road import Road

from lad_drive.constants import ROAD_BEV_CELLS, ROAD_BEV_HI, ROAD_BEV_LO
from lad_drive.data.frames import carla_world_to_gps, carla_yaw_to_compass
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed
from lad_drive.sim.cameras import BoxActor, CameraRig
from lad_drive.sim.config import as_sim_config, plain_config
from lad_drive.sim.expert import Expert
from lad_drive.sim.infractions import InfractionMonitor
from lad_drive.sim.lidar import Lidar, barrier_segments
from lad_drive.sim.lights import RED, LightController
from lad_drive.sim.navigation import Stretch, misleading_instruction, plan_instructions, stretch_at
from lad_drive.sim.raster import LaneDirections, build_raster, ego_grid
from lad_drive.sim.scene import Scene, build_scene
from lad_drive.sim.types import Control, Observation, RouteSpec
from lad_drive.sim.vehicles import EgoVehicle, TrafficVehicle, as_box, spawn_traffic
from lad_drive.sim.walkers import ACTORS_TPE, CROSSING, spawn_crossings
from lad_drive.sim.weather import weather_parameters


def _seed(*parts) -> int:
    return stable_seed(repr(parts))


class EmbeddedWorld:
    """Language-driving world: ``reset(route) -> Observation``, ``step(Control) -> (Observation, done)``."""

    def __init__(self, cfg=None, instruction_table=None):
        self.cfg = plain_config(as_sim_config(cfg))
        w = self.cfg.world
        self.dt = float(w.physics_dt_s)
        self.substeps = int(w.substeps_per_tick)
        if self.substeps < 1 or self.dt <= 0:
            raise ConfigError("sim.world.physics_dt_s must be > 0 and substeps_per_tick >= 1")
        self.tick_s = self.dt * self.substeps
        self._table = instruction_table
        self.scene: Scene | None = None
        self.tick = 0

    # --- contract C4 ----------------------------------------------------------------------------------------

    def reset(self, route: RouteSpec) -> Observation:
        cfg = self.cfg
        self.spec = route
        self.scene = build_scene(route, cfg.world.road)
        self.rng = np.random.default_rng(_seed("scene", route.scene_seed))
        night = route.weather_id in set(int(v) for v in cfg.sensors.cameras.night_weathers)
        brightness = float(cfg.sensors.cameras.night_brightness) if night else 1.0
        self.raster = build_raster(self.scene, cfg.world, cfg.sensors.cameras, brightness)
        self._lane_directions: LaneDirections | None = None  # drawn on first use
        self.cameras = CameraRig(cfg.sensors.cameras, brightness)
        self.lidar = Lidar(cfg.sensors.lidar, barrier_segments(self.scene.barriers),
                           np.random.default_rng(_seed("lidar", route.scene_seed)))
        self.road = Road(network=self.scene.network, np_random=np.random.RandomState(_seed("idm", route.scene_seed)),
                         record_history=False)
        r = self.scene.route
        self.ego = EgoVehicle(self.road, r.points[0].copy(), float(r.heading[0]), float(cfg.world.ego.initial_speed_mps),
                              cfg.world.ego)
        self.road.vehicles.append(self.ego)
        self.traffic: list[TrafficVehicle] = spawn_traffic(self.scene, self.road, self.ego, cfg.world.traffic,
                                                           route.traffic_density, self.rng)
        self.road.vehicles.extend(self.traffic)
        self.monitor = InfractionMonitor(r, self.raster, cfg.world.infractions, self.tick_s)
        tl = cfg.world.traffic_lights
        self.lights = LightController(self.scene.lights, float(tl.green_s), float(tl.yellow_s),
                                      np.random.default_rng(_seed("lights", route.scene_seed)))
        self.lights.update(self.road, 0.0)
        self._light_boxes = self._light_geometry()
        self._junction_lanes = {sl.index for sl in self.scene.lanes if sl.definition.junction}
        nav_rng = np.random.default_rng(_seed("navigation", route.route_id, route.scene_seed))
        self.stretches: list[Stretch] = plan_instructions(
            self.scene.manoeuvres, r.length, nav_rng, lead_m=tuple(float(v) for v in cfg.suites.instruction_lead_m),
            tail_m=float(cfg.suites.instruction_tail_m), distance_prob=float(cfg.suites.distance_variant_prob))
        self._text_rng = np.random.default_rng(_seed("text", route.route_id))
        self._gnss_rng = np.random.default_rng(_seed("gnss", route.scene_seed))
        self._texts: dict[int, str] = {}
        self._nodes = self._route_nodes()
        self._expert: Expert | None = None
        # Benchmark tracks only (lad_drive.sim.benchmark): crossing pedestrians / cyclists with their notices, and
        # misleading instructions. A default route has neither, and none of this touches its RNG streams.
        self.crossers = spawn_crossings(route.crossings, r) if route.crossings else []
        self._notices_due = sorted((float(c["route_s"]) - float(c["notice"]["lead_m"]), k)
                                   for k, c in enumerate(route.crossings) if c.get("notice"))
        self._notice: list | None = None  # [id, text, ticks left]
        self._notice_text_rng = (np.random.default_rng(_seed("notice", route.route_id))  # own stream: the navigation
                                 if self._notices_due else None)                       # texts stay as they are
        self.notices: list[dict] = []
        self._mislead_rng = (np.random.default_rng(_seed("misleading", route.route_id, route.scene_seed))
                             if route.misleading else None)
        self._shown_stretch: int | None = None
        self._mislead: list | None = None  # [id, args, text, observations left]
        self.misleading_events: list[dict] = []
        self.tick = 0
        self.last_control = Control()
        self._odd = self._lidar(half=1)
        return self._observe()

    def step(self, control: Control) -> tuple[Observation, bool]:
        done = self.advance(control, sensors=True)
        return self._observe(), done

    def route_record(self) -> dict:
        record = self.monitor.record(self.spec.route_id)
        record.update({"suite": self.spec.suite, "town_id": self.spec.town_id, "weather_id": self.spec.weather_id,
                       "family": self.spec.family, "ticks": self.tick, "tick_s": self.tick_s})
        if self.spec.misleading:
            record["misleading"] = list(self.misleading_events)
        if self._notices_due or self.notices:
            record["notices"] = list(self.notices)
        return record

    # --- privileged hooks (expert, recorder, tests) ---------------------------------------------------------

    def advance(self, control: Control, sensors: bool = False) -> bool:
        """One tick of physics, traffic and infraction checks; returns done. ``sensors=False`` skips the
        intermediate LiDAR half sweep (privileged agents, benchmarks)."""
        if self.scene is None:
            raise RuntimeError("EmbeddedWorld.step() before reset(route)")
        if self.monitor.done:
            return True
        self.last_control = control.clipped()
        self.ego.apply(self.last_control)
        before = self.monitor.progress
        for i in range(self.substeps):
            self.road.act()
            self.road.step(self.dt)
            if sensors and i == self.substeps - 2:
                self._odd = self._lidar(half=1)
        if sensors and self.substeps == 1:
            self._odd = self._lidar(half=1)
        self._despawn()
        self.tick += 1
        for actor in self.crossers:  # benchmark tracks only: a default route has none (and no notices)
            actor.update(self.monitor.progress, self.tick_s)
        self.monitor.update(self.ego, self.traffic, self._present_crossers())
        self._issue_notices()
        for light in self.scene.lights:  # crossing a stop line on red (LB1.0 RunningRedLightTest)
            if light.route_s is not None and before < light.route_s <= self.monitor.progress \
                    and self.lights.state(light, self.monitor.game_time) == RED:
                self.monitor.red_light(light.light_id, self.ego.position)
        self.lights.update(self.road, self.monitor.game_time)
        return self.monitor.done

    @property
    def done(self) -> bool:
        return self.monitor.done

    @property
    def progress(self) -> float:
        return self.monitor.progress

    def max_ticks(self) -> int:
        return int(math.ceil(float(self.cfg.world.max_ticks_factor) * self.monitor.timeout_s / self.tick_s))

    def expert_control(self) -> Control:
        if self._expert is None:
            self._expert = Expert(self.cfg.expert, self.cfg.world.ego, self.scene.route, self.tick_s)
        light = self.lights.next_on_route(self.progress, float(self.cfg.world.traffic_lights.affect_distance_m))
        light_ahead = None if light is None else (light.light_id, float(light.route_s),
                                                  self.lights.state(light, self.monitor.game_time))
        return self._expert.act(self.ego.position, float(self.ego.heading), float(self.ego.speed), self.progress,
                                self.traffic + self._present_crossers(), light_ahead)

    @property
    def expert_state(self):
        return None if self._expert is None else self._expert.state

    def gps(self) -> tuple[float, float]:
        gx, gy = carla_world_to_gps(float(self.ego.position[0]), float(self.ego.position[1]))
        return float(gx), float(gy)

    def compass(self) -> float:
        return float(carla_yaw_to_compass(float(self.ego.heading)))

    def route_nodes(self) -> tuple[int, int]:
        """(near, far) node indices into the dense route: the current node and the target point."""
        s_nodes = self.scene.route.s[self._nodes]
        min_d = float(self.cfg.world.route_nodes.min_distance_m)
        far = int(np.searchsorted(s_nodes, self.progress + min_d, side="right"))
        far = min(far, len(self._nodes) - 1)
        near = max(0, min(int(np.searchsorted(s_nodes, self.progress, side="right")) - 1, far))
        return int(self._nodes[near]), int(self._nodes[far])

    def measurements(self) -> dict:
        """LMDrive ``BaseAgent.save`` keys for this tick (expert state included when the expert drives)."""
        r = self.scene.route
        gx, gy = self.gps()
        near, far = self.route_nodes()
        near_g = carla_world_to_gps(*r.points[near])
        far_g = carla_world_to_gps(*r.points[far])
        here = r.at(self.progress)
        upcoming = r.at(self.progress + float(self.cfg.world.route_nodes.min_distance_m))
        n_future = int(self.cfg.world.route_nodes.future_waypoints)
        fut = r.points[here:here + n_future]
        fut_g = np.stack(carla_world_to_gps(fut[:, 0], fut[:, 1]), 1)
        state = self.expert_state
        c = self.last_control
        lane_ids, junction_ids = self._present_vehicles()
        light = self.lights.next_on_route(self.progress, float(self.cfg.world.traffic_lights.affect_distance_m))
        light_state = None if light is None else self.lights.state(light, self.monitor.game_time)
        return {
            "gps_x": gx, "gps_y": gy,
            "x": float(self.ego.position[0]), "y": float(self.ego.position[1]),
            "theta": self.compass(),
            "speed": float(self.ego.speed),
            "target_speed": float(state.target_speed) if state else float(self.cfg.expert.target_speed_mps),
            "x_command": float(far_g[0]), "y_command": float(far_g[1]),
            "command": int(r.options[upcoming]), "gt_command": int(r.options[here]),
            "near_node_x": float(near_g[0]), "near_node_y": float(near_g[1]), "near_command": int(r.options[near]),
            "far_node_x": float(far_g[0]), "far_node_y": float(far_g[1]), "far_command": int(r.options[far]),
            "future_waypoints": [[float(p[0]), float(p[1]), int(o)] for p, o in zip(fut_g, r.options[here:here + n_future])],
            "steer": float(c.steer), "throttle": float(c.throttle), "brake": float(c.brake),
            "is_junction": bool(r.junction[here]),
            "is_vehicle_present": sorted(set(state.hazard_ids) | ({state.lead_id} if state and state.lead_id else set()))
            if state else [],
            "is_bike_present": self._crossing_ids("cyclist"),
            "is_lane_vehicle_present": lane_ids,
            "is_junction_vehicle_present": junction_ids,
            "is_pedestrian_present": self._crossing_ids("pedestrian"),
            "is_red_light_present": [light.light_id] if light is not None and light_state == RED else [],
            "is_stop_sign_present": [],
            "should_slow": bool(state.should_slow) if state else False,
            "should_brake": bool(state.should_brake) if state else False,
            "affected_light_id": None if light is None else int(light.light_id),
            "weather": weather_parameters(self.spec.weather_id),
            "weather_id": int(self.spec.weather_id),
        }

    def road_bev(self) -> np.ndarray:
        """The drivable area around the car (uint8 [ROAD_BEV_CELLS]², 1 = road or junction surface) in its ego
        frame: the recorder's ``road_bev/%04d.png``, the target of model.drivable_head."""
        return ego_grid(self.raster, self.raster.drivable, self.ego.position, float(self.ego.heading),
                        ROAD_BEV_LO, ROAD_BEV_HI, ROAD_BEV_CELLS)

    @property
    def lane_directions(self) -> LaneDirections:
        """Which way each lane pixel of this route's scene runs (drawn once per route, on first use; the
        ``own_lanes`` selection of scripts/closed_loop_diagnosis.py reads it)."""
        if self._lane_directions is None:
            self._lane_directions = LaneDirections.build(self.scene, self.raster)
        return self._lane_directions

    def actors_data(self) -> dict:
        """``{id: {loc, ori, box, vel, tpe}}`` in CARLA world coordinates for vehicles near the ego."""
        out = {}
        radius = float(self.cfg.world.actors_radius_m)
        for v in self.traffic:
            if np.linalg.norm(v.position - self.ego.position) > radius:
                continue
            h = float(v.heading)
            vel = v.velocity
            out[str(v.actor_id)] = {
                "loc": [float(v.position[0]), float(v.position[1]), 0.0],
                "ori": [math.cos(h), math.sin(h), 0.0],
                "box": [v.LENGTH / 2.0, v.WIDTH / 2.0, v.HEIGHT / 2.0],
                "vel": [float(vel[0]), float(vel[1]), 0.0],
                "tpe": 0,
            }
        for light in self.scene.lights:
            if np.linalg.norm(light.stop_xy - self.ego.position) > radius:
                continue
            out[str(light.light_id)] = {
                "loc": [float(light.stop_xy[0]), float(light.stop_xy[1]), 0.0],
                "ori": [math.cos(light.heading), math.sin(light.heading), 0.0],
                "box": [0.5, float(light.lane_width) / 2.0, 1.5],  # trigger volume over the stop line
                "vel": [0.0, 0.0, 0.0],
                "tpe": 2,
                "sta": int(self.lights.state(light, self.monitor.game_time)),
            }
        for a in self.crossers:
            if not a.present or np.linalg.norm(a.position - self.ego.position) > radius:
                continue
            vel = a.velocity
            out[str(a.actor_id)] = {
                "loc": [float(a.position[0]), float(a.position[1]), 0.0],
                "ori": [math.cos(a.heading), math.sin(a.heading), 0.0],
                "box": [a.LENGTH / 2.0, a.WIDTH / 2.0, a.HEIGHT / 2.0],
                "vel": [float(vel[0]), float(vel[1]), 0.0],
                "tpe": ACTORS_TPE[a.kind],
            }
        return out

    # --- internals ------------------------------------------------------------------------------------------

    def _route_nodes(self) -> np.ndarray:
        r = self.scene.route
        spacing = float(self.cfg.world.route_nodes.spacing_m)
        idx = {0, len(r.s) - 1}
        change = np.flatnonzero(np.diff(r.junction.astype(np.int8)) != 0)
        idx |= {int(i) for i in change} | {int(i) + 1 for i in change}
        last = 0.0
        for i, s in enumerate(r.s):
            if s - last >= spacing:
                idx.add(i)
                last = s
        return np.array(sorted(idx))

    def _present_vehicles(self) -> tuple[list[int], list[int]]:
        lane_ids, junction_ids = [], []
        scan = float(self.cfg.expert.hazard_scan_m)
        for v in self.traffic:
            if np.linalg.norm(v.position - self.ego.position) > scan:
                continue
            if v.lane_index[:2] == self.ego.lane_index[:2]:
                lane_ids.append(int(v.actor_id))
            if v.lane_index in self._junction_lanes:
                junction_ids.append(int(v.actor_id))
        return lane_ids, junction_ids

    def _despawn(self) -> None:
        """Remove traffic that left the scene, drove off its lane, or got stuck in an IDM gridlock."""
        far = float(self.cfg.world.traffic.despawn_distance_m)
        stuck_s = float(self.cfg.world.traffic.stuck_despawn_s)
        lane_drop_m = float(self.cfg.world.traffic.lane_drop_despawn_m)
        overrun_m = float(self.cfg.world.traffic.dead_end_overrun_m)
        off_lane = float(self.cfg.world.traffic.off_lane_widths)
        keep = []
        for v in self.traffic:
            v.stopped_s = getattr(v, "stopped_s", 0.0) + self.tick_s if v.speed < 0.1 else 0.0
            lane = v.lane
            s, lat = lane.local_coordinates(v.position)
            ended = s > lane.length + overrun_m and not self.scene.network.graph.get(v.lane_index[1])
            stuck = v.stopped_s > stuck_s
            ended = ended or (v.lane_index in self.scene.terminating and s > lane.length - lane_drop_m)
            if np.linalg.norm(v.position - self.ego.position) > far or ended or stuck or abs(lat) > off_lane * lane.width:
                self.road.vehicles.remove(v)
            else:
                keep.append(v)
        self.traffic = keep

    def _light_geometry(self) -> list[tuple]:
        """(light, pole position) per light: the pole stands right of the controlled lane at the stop line."""
        offset = float(self.cfg.world.traffic_lights.pole_offset_m)
        out = []
        for light in self.scene.lights:
            right = np.array([-math.sin(light.heading), math.cos(light.heading)])
            out.append((light, light.stop_xy + (light.lane_width / 2.0 + offset) * right))
        return out

    def _actors(self):
        return [as_box(v) for v in self.traffic] + [a.box() for a in self._present_crossers()]

    def _present_crossers(self) -> list:
        """The crossing pedestrians / cyclists in the world now (spawned and not yet gone)."""
        return [a for a in self.crossers if a.present]

    def _crossing_ids(self, kind: str) -> list[int]:
        """Crossing actors of ``kind`` on their way within the expert's hazard scan (LMDrive ``is_*_present``)."""
        scan = float(self.cfg.expert.hazard_scan_m)
        return [a.actor_id for a in self.crossers if a.kind == kind and a.state == CROSSING
                and np.linalg.norm(a.position - self.ego.position) <= scan]

    def _issue_notices(self) -> None:
        """A crossing's notice (LMDrive 50 pedestrian / 51 bicycle) once the ego is ``lead_m`` before it, held for
        ``ticks`` ticks; a later notice replaces an earlier one."""
        if self._notice is not None:
            self._notice[2] -= 1
            if self._notice[2] <= 0:
                self._notice = None
        while self._notices_due and self.progress >= self._notices_due[0][0]:
            _, k = self._notices_due.pop(0)
            notice = self.spec.crossings[k]["notice"]
            iid = int(notice["instruction_id"])
            text = self._render(iid, [], self._notice_text_rng)
            self._notice = [iid, text, int(notice["ticks"])]
            self.notices.append({"tick": self.tick, "instruction_id": iid, "text": text,
                                 "actor_id": self.crossers[k].actor_id})

    def _visible_actors(self):
        """Vehicles plus traffic-light poles and heads (cameras only; LiDAR sees vehicles and road edges)."""
        tl, colours = self.cfg.world.traffic_lights, self.cfg.sensors.cameras.colours
        boxes = self._actors()
        for light, pole in self._light_boxes:
            state = self.lights.state(light, self.monitor.game_time)
            pole_h = float(tl.pole_height_m)
            boxes.append(BoxActor(light.light_id, float(pole[0]), float(pole[1]), light.heading, 0.2, 0.2, pole_h, 2,
                                  colour=tuple(colours.light_pole)))
            boxes.append(BoxActor(light.light_id, float(pole[0]), float(pole[1]), light.heading, 0.4, 0.4,
                                  float(tl.head_height_m), 2, base=pole_h, colour=tuple(colours.light[state])))
        return boxes

    def _lidar(self, half: int, actors=None) -> np.ndarray:
        actors = self._actors() if actors is None else actors
        return self.lidar.sweep(self.ego.position, float(self.ego.heading), actors, half)

    def _noisy_gps(self) -> tuple[float, float]:
        """The GNSS the agent sees (``sensors.gnss.noise_std_m``); recorded measurements stay exact."""
        gx, gy = self.gps()
        std = float(self.cfg.sensors.gnss.noise_std_m)
        if std > 0:
            nx, ny = self._gnss_rng.normal(0.0, std, 2)
            gx, gy = gx + float(nx), gy + float(ny)
        return gx, gy

    def _render(self, instruction_id: int, args: list, rng: np.random.Generator) -> str:
        if self._table is None:
            from lad_drive.data.instructions import InstructionTable

            self._table = InstructionTable.load()
        return self._table.render(instruction_id, args, rng)

    def _instruction_text(self, index: int) -> str:
        if index not in self._texts:
            st = self.stretches[index]
            self._texts[index] = self._render(st.instruction_id, list(st.args), self._text_rng)
        return self._texts[index]

    def _instruction(self, index: int) -> tuple[int, list, str]:
        """(id, args, text) the agent is given on stretch ``index``: the stretch's own instruction, or — on a route
        with ``misleading`` — with probability ``probability`` after an instruction change, for ``steps``
        observations, one the road here cannot satisfy (``navigation.misleading_instruction``)."""
        st = self.stretches[index]
        if self._mislead_rng is not None:
            changed = self._shown_stretch is not None and index != self._shown_stretch
            self._shown_stretch = index
            if changed:
                self._mislead = None  # a new instruction always ends a misleading one
                if self._mislead_rng.random() < float(self.spec.misleading["probability"]):
                    from_, to, lane_id = self.ego.lane_index
                    lanes = len(self.scene.network.graph[from_][to])
                    choice = misleading_instruction(st.rule, int(lane_id), lanes)
                    if choice is not None:
                        rule, iid = choice
                        text = self._render(iid, [], self._mislead_rng)
                        self._mislead = [iid, [], text, int(self.spec.misleading["steps"])]
                        self.misleading_events.append({"tick": self.tick, "rule": rule, "instruction_id": iid,
                                                       "instead_of": int(st.instruction_id),
                                                       "steps": int(self.spec.misleading["steps"])})
            if self._mislead is not None:
                iid, args, text, left = self._mislead
                self._mislead = [iid, args, text, left - 1] if left > 1 else None
                return iid, list(args), text
        return int(st.instruction_id), list(st.args), self._instruction_text(index)

    def _observe(self) -> Observation:
        index = stretch_at(self.stretches, self.progress)
        instruction_id, instruction_args, instruction_text = self._instruction(index)
        _, far = self.route_nodes()
        tp = carla_world_to_gps(*self.scene.route.points[far])
        actors = self._actors()
        views = self.cameras.render(self.raster, self.ego.position, float(self.ego.heading), self._visible_actors())
        return Observation(
            cameras=views,
            lidar=self._lidar(half=0, actors=actors),
            lidar_odd=self._odd,
            speed=float(self.ego.speed),
            compass=self.compass(),
            gps=self._noisy_gps(),
            target_point=(float(tp[0]), float(tp[1])),
            instruction_id=instruction_id,
            instruction_args=instruction_args,
            instruction_text=instruction_text,
            tick=self.tick,
            command=int(self.scene.route.options[self.scene.route.at(self.progress)]),
            notice_text=None if self._notice is None else self._notice[1],
            notice_id=None if self._notice is None else self._notice[0],
        )
