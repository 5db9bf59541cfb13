"""Where a closed-loop failure comes from: the control law, the model's trajectories, or the states the model visits.

Drives every route of a suite three ways through the agent's own ``WaypointController`` and prints, per route, the
driving score, the car's heading error against the road away from junctions (degrees), and the aim point's lateral error (mean of waypoints ``agent.controller.aim_waypoints``) against the
route sampled at the expert's target speed (the "oracle" waypoints):

* ``oracle``: the oracle waypoints drive (is the control law able to keep the lane?);
* ``expert``: the expert drives, the model only predicts (are the model's trajectories right on the expert's states?);
* ``model``: the model drives (what happens on the states it visits itself);
* ``best_mode``: the model drives, but of its 20 modes the one nearest the oracle waypoints (mean distance) is
  driven: the ceiling of any mode selection, learned or not;
* ``on_route``: the model drives its highest-scored mode among those whose waypoints all lie on the route's lanes
  (the world's privileged map; the model's own choice when none does): what a perfect drivable-area perception
  would give as a mode filter;
* ``on_road``: the same with the drivable area (any road surface or junction, not only the route's lanes): what a
  perception that cannot know the route could supply.
* ``own_lanes``: the same with the lanes that run the car's way (a lane whose direction at the waypoint is within
  90° of the car's heading, on any road) and junction surfaces: what a lane-level perception that cannot know the
  route could supply — it vetoes the oncoming lanes, which ``on_road`` allows.
* ``toward_target``: the most confident mode among those whose path (the car, then its waypoints) passes within
  ``TARGET_MARGIN_M`` of the closest approach any mode makes to the route's target point (the agent's own input,
  LMDrive's RoutePlanner point): no privileged map, only what a leaderboard agent is given — the agent's
  ``inference.target_margin_m`` (lad_drive/agent/mode_selection.py).

    python scripts/closed_loop_diagnosis.py outputs/tiny/checkpoints/last.ckpt --modes oracle expert model
    python scripts/closed_loop_diagnosis.py outputs/tiny/checkpoints/last.ckpt --modes model --trace 0   # per tick
    python scripts/closed_loop_diagnosis.py CKPT --seed 1001 --modes model own_lanes --out DIR   # results files

``--out`` writes each mode's drives as a leaderboard results file ``DIR/<mode>_<suite>_seed<seed>.json``, to pair
with ``lad-eval summarize --compare``; the ``model`` file equals ``lad-eval closed-loop``'s at one thread per route.

Used for docs/results.md, "Why the closed loop fails". Needs SDL_VIDEODRIVER=offscreen on a headless machine.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from lad_drive.agent.config import as_agent_config
from lad_drive.agent.mode_selection import toward_point
from lad_drive.agent.pid import WaypointController
from lad_drive.constants import NUM_WAYPOINTS
from lad_drive.eval.closed_loop import outcome_from_world_record, route_noise_seed, sim_config, suite_routes
from lad_drive.eval.leaderboard import results_document, route_record, write_results
from lad_drive.sim.raster import ego_points_to_world
from lad_drive.sim.types import Control

WAYPOINT_DT_S = 0.5
SELECTIONS = ("best_mode", "on_route", "on_road", "own_lanes", "toward_target")  # the model draws, the script picks
TARGET_MARGIN_M = 2.0  # toward_target: experiment=tiny's agent.inference.target_margin_m (docs/results.md §35)


def oracle_waypoints(world) -> np.ndarray:
    """[NUM_WAYPOINTS, 2] ego-frame route points at the expert's target speed (the world frame is y-down)."""
    world.expert_control()  # updates the expert's state (target speed) for this tick
    speed = max(float(world.expert_state.target_speed), 0.0)
    route = world.scene.route
    points = route.points[[route.at(world.progress + speed * WAYPOINT_DT_S * k) for k in range(1, NUM_WAYPOINTS + 1)]]
    return to_ego(world, points)


def to_ego(world, points: np.ndarray) -> np.ndarray:
    """World points [N, 2] (y-down, highway-env) -> the ego frame (x forward, y left)."""
    d = np.asarray(points) - np.asarray(world.ego.position)
    h = float(world.ego.heading)
    return np.stack([d @ np.array([math.cos(h), math.sin(h)]), d @ np.array([math.sin(h), -math.cos(h)])], axis=-1)


def heading_error_deg(world) -> float | None:
    """The car's heading minus the route's at its progress (degrees, + = turned left of the road), away from
    junctions only (inside one the route's heading turns by design); None inside a junction."""
    route = world.scene.route
    i = route.at(world.progress)
    if bool(route.junction[i]):
        return None
    # highway-env's world is y-down: its heading grows clockwise on screen, so left of the road is negative there.
    return -math.degrees(math.atan2(math.sin(world.ego.heading - route.heading[i]),
                                    math.cos(world.ego.heading - route.heading[i])))


def trace_line(world, agent, oracle: np.ndarray) -> str:
    """One tick of ``--trace``: the car's offset from the route (m, + = left), its heading error away from
    junctions (+ = turned left of the road) and the heading head's δ̂ (when the model has one), the model's
    waypoints (ego frame), the oracle's lateral offsets and p̂."""
    route = world.scene.route
    offset = -float(to_ego(world, route.points[route.at(world.progress)][None])[0, 1])  # car left of the route: +
    trajectory = agent.last.trajectory
    probs = agent.last.action_probs
    heading = heading_error_deg(world)
    heading_text = "junction" if heading is None else f"{heading:+5.1f}°"
    turn = agent.last.heading_correction
    turn_text = "" if turn is None else f" δ̂ {math.degrees(turn):+5.1f}°"
    return (f"tick {world.tick:4d} progress {world.progress:6.1f} m speed {world.ego.speed:4.1f} offset {offset:+5.2f}"
            f" heading {heading_text}{turn_text}"
            f" | model x {np.round(trajectory[:, 0], 1)} y {np.round(trajectory[:, 1], 2)}"
            f" | oracle y {np.round(oracle[:, 1], 2)}"
            f" | p̂ {np.round(np.asarray(probs).reshape(-1), 2) if probs is not None else '-'}")


def to_world(world, points: np.ndarray) -> np.ndarray:
    """Ego-frame points [..., 2] -> the world frame (the inverse of :func:`to_ego`)."""
    return ego_points_to_world(world.ego.position, float(world.ego.heading), points)


def on_own_lanes(world, points: np.ndarray) -> np.ndarray:
    """Bool per world point: on a junction, or on a lane running within 90° of the car's heading (the world's lane
    directions: the map a lane-level perception would have to learn)."""
    return world.lane_directions.own_direction(points, float(world.ego.heading))


def select_mode(mode: str, world, tick, oracle: np.ndarray) -> np.ndarray:
    """The mode to drive in the ``best_mode`` / ``on_route`` / ``on_road`` / ``own_lanes`` diagnoses (see the
    module docstring)."""
    modes = np.asarray(tick.modes)
    if mode == "best_mode":
        return modes[int(np.argmin(np.linalg.norm(modes - oracle[None], axis=-1).mean(-1)))]
    raster = world.raster
    points = to_world(world, modes).reshape(-1, 2)
    if mode == "own_lanes":
        keep = on_own_lanes(world, points).reshape(len(modes), -1).all(axis=1)
    elif mode == "toward_target":  # the agent's inference.target_margin_m, applied here to the model's own drive
        return modes[toward_point(modes, tick.mode_scores, tick.target_point, TARGET_MARGIN_M)]
    else:
        mask = raster.route_lanes if mode == "on_route" else raster.drivable
        keep = raster.lookup(mask, points).reshape(len(modes), -1).all(axis=1)
    if not keep.any():
        return tick.trajectory
    scores = np.where(keep, np.asarray(tick.mode_scores, dtype=np.float64), -np.inf)
    return modes[int(np.argmax(scores))]


def drive(mode: str, routes, world, agent, controller, seed: int, aim: list[int],
          trace: int | None = None, trace_every: int = 10) -> list[dict]:
    rows, records = [], []
    for index, route in enumerate(routes):
        obs = world.reset(route)
        controller.reset()
        agent.reset(route_noise_seed(seed, route.route_id))
        errors, headings, started, done = [], [], time.perf_counter(), False
        while not done and world.tick < world.max_ticks():
            oracle = oracle_waypoints(world)
            if mode == "oracle":
                if world.tick < agent.initial_brake_ticks:  # as the agent does
                    control = Control(0.0, 0.0, 1.0)
                else:
                    decision = controller.step(oracle, float(world.ego.speed))
                    control = Control(decision.steer, decision.throttle, decision.brake).clipped()
            else:
                control = agent.step(obs, timestamp=obs.tick * world.tick_s)
                if mode in SELECTIONS and agent.last.modes is not None:
                    agent.last.trajectory = select_mode(mode, world, agent.last, oracle)
                    decision = controller.step(agent.last.trajectory, float(world.ego.speed))
                    control = Control(decision.steer, decision.throttle, decision.brake).clipped()
                if agent.last.trajectory is not None:
                    errors.append(float(agent.last.trajectory[aim].mean(0)[1] - oracle[aim].mean(0)[1]))
                    if index == trace and world.tick % trace_every == 0:
                        print(f"[{mode} {route.route_id}] {trace_line(world, agent, oracle)}")
                if mode == "expert":
                    control = world.expert_control()
            headings.append(heading_error_deg(world))
            obs, done = world.step(control)
        record = route_record(outcome_from_world_record(world.route_record(), index, time.perf_counter() - started,
                                                        {"noise_seed": route_noise_seed(seed, route.route_id)}))
        records.append(record)
        err = np.abs(np.asarray(errors)) if errors else np.array([np.nan])
        away = np.abs([h for h in headings if h is not None]) if any(h is not None for h in headings) \
            else np.array([np.nan])
        rows.append({"route": route.route_id, "DS": record["scores"]["score_composed"],
                     "RC": record["scores"]["score_route"],
                     "infractions": sorted(k for k, v in record["infractions"].items() if v),
                     "lat_mean": float(np.mean(err)), "lat_p90": float(np.percentile(err, 90)),
                     "head_mean": float(np.mean(away)), "head_p90": float(np.percentile(away, 90))})
    return rows, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--suite", default="tiny")
    parser.add_argument("--seed", type=int, default=42, help="the run's seed (routes and diffusion noise)")
    parser.add_argument("--modes", nargs="+", default=["oracle", "expert", "model"],
                        choices=["oracle", "expert", "model", *SELECTIONS])
    parser.add_argument("--trace", type=int, default=None, metavar="INDEX",
                        help="print every 10th tick of this route (index in the suite) in the model / expert modes")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="write each mode's drives as DIR/<mode>_<suite>_seed<seed>.json (leaderboard format)")
    args = parser.parse_args()

    from lad_drive.agent.loading import build_agent
    from lad_drive.sim import EmbeddedWorld

    sim_cfg = sim_config(None)
    routes = suite_routes(args.suite, args.seed, sim_cfg, None)
    world = EmbeddedWorld(sim_cfg)
    agent_cfg = as_agent_config(None)
    agent = build_agent(args.checkpoint, agent_cfg, None)
    controller = WaypointController(agent_cfg["controller"])
    aim = [int(i) for i in agent_cfg["controller"]["aim_waypoints"]]
    for mode in args.modes:
        rows, records = drive(mode, routes, world, agent, controller, args.seed, aim, args.trace)
        if args.out is not None:
            path = write_results(args.out / f"{mode}_{args.suite}_seed{args.seed}.json",
                                 results_document(records, len(routes), extra={"diagnosis_mode": mode}))
            print(f"wrote {path}")
        print(f"\n{mode}: mean DS {np.mean([r['DS'] for r in rows]):.1f}")
        print(f"{'route':<16} {'DS':>6} {'RC':>6} {'lat mean':>9} {'lat p90':>8} {'|head| mean':>11} "
              f"{'|head| p90':>10}  infractions")
        for r in rows:
            print(f"{r['route']:<16} {r['DS']:6.1f} {r['RC']:6.1f} {r['lat_mean']:9.2f} {r['lat_p90']:8.2f} "
                  f"{r['head_mean']:11.1f} {r['head_p90']:10.1f}  {', '.join(r['infractions']) or '-'}")
        print(f"{'all':<16} {np.mean([r['DS'] for r in rows]):6.1f} {np.mean([r['RC'] for r in rows]):6.1f} "
              f"{np.nanmean([r['lat_mean'] for r in rows]):9.2f} {'':>8} {np.nanmean([r['head_mean'] for r in rows]):11.1f}")


if __name__ == "__main__":
    main()
