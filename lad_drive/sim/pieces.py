"""Road pieces (straight, 4-way intersection, T-junction, roundabout) in a piece-local frame.

A piece is built with its entry at the origin heading along +x, in highway-env's world convention (x right, y down
on screen, heading clockwise on screen; seen from above the same handedness as CARLA's world). Lane indices grow to
the *right* of the driving direction. Each piece returns its lanes (as highway-env lane factories), the ego's route
through it with RoadOption labels, the pose where the next piece attaches and the manoeuvre it asks for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane

from lad_drive.errors import ConfigError

# RoadOption values (CARLA): 1 LEFT, 2 RIGHT, 3 STRAIGHT, 4 LANEFOLLOW, 5 CHANGELANELEFT, 6 CHANGELANERIGHT.
LEFT, RIGHT, STRAIGHT, LANEFOLLOW, CHANGELANELEFT, CHANGELANERIGHT = 1, 2, 3, 4, 5, 6
TURN_OPTION = {"L": LEFT, "R": RIGHT, "S": STRAIGHT}
# Border markings: "none" (open to a neighbour or a junction), "dashed" (between lanes), "solid" (road edge),
# "centre" (between the two directions).
MARKINGS = ("none", "dashed", "solid", "centre")


@dataclass
class LaneDef:
    """A lane in piece-local coordinates; ``geometry`` is ("straight", start, end) or ("arc", centre, r, p0, p1, cw)."""

    start_node: str
    end_node: str
    geometry: tuple
    width: float
    left: str = "none"
    right: str = "none"
    on_route_road: bool = False  # a lane the ego may use without leaving its route lanes (LB1.0 sense)
    traffic: bool = True  # traffic may be spawned on it
    junction: bool = False  # inside an intersection box or a roundabout

    def build(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0), speed_limit: float = 10.0) -> AbstractLane:
        """The highway-env lane, moved by the rigid ``pose`` (x, y, heading) of the piece in the world."""
        tx, ty, th = pose
        c, s = math.cos(th), math.sin(th)

        def move(p):
            return np.array([tx + c * p[0] - s * p[1], ty + s * p[0] + c * p[1]])

        if self.geometry[0] == "straight":
            _, a, b = self.geometry
            return StraightLane(move(a), move(b), width=self.width, speed_limit=speed_limit)
        _, centre, radius, p0, p1, clockwise = self.geometry
        return CircularLane(move(centre), radius, p0 + th, p1 + th, clockwise=clockwise, width=self.width,
                            speed_limit=speed_limit)


@dataclass
class Manoeuvre:
    """What the piece asks of the driver, between route arc lengths ``start_s`` and ``end_s`` (piece-local)."""

    kind: str  # follow, lane_change, turn, tjunction, roundabout
    option: str  # L/R/S for turns and lane changes, "1"/"2"/"3" for roundabout exits, "" for follow
    start_s: float
    end_s: float


@dataclass
class Piece:
    lanes: list[LaneDef]
    route_points: np.ndarray  # [N, 2] piece-local, spacing ~ sample_spacing
    route_options: np.ndarray  # [N] RoadOption per route point
    route_junction: np.ndarray  # [N] bool
    exit_pose: tuple[float, float, float]
    manoeuvre: Manoeuvre
    junction_polygons: list[np.ndarray] = field(default_factory=list)  # drivable areas that are not lanes
    barriers: list[np.ndarray] = field(default_factory=list)  # extra road-edge polylines (e.g. T-junction far side)
    exit_node: str = ""  # where the next piece attaches
    lights: list[dict] = field(default_factory=list)  # signalised stop lines (piece-local), see lights.py


def sample_lane(lane: AbstractLane, spacing: float) -> np.ndarray:
    n = max(2, int(math.ceil(lane.length / spacing)) + 1)
    s = np.linspace(0.0, lane.length, n)
    return np.array([lane.position(float(v), 0.0) for v in s])


def _concat(parts: list[tuple[np.ndarray, int, bool]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join route polylines, dropping each duplicated joint point."""
    pts, opts, junc = [], [], []
    for i, (p, option, junction) in enumerate(parts):
        p = p if i == 0 else p[1:]
        pts.append(p)
        opts.append(np.full(len(p), option, dtype=np.int64))
        junc.append(np.full(len(p), junction, dtype=bool))
    return np.concatenate(pts), np.concatenate(opts), np.concatenate(junc)


def _arc_length(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def straight_piece(prefix: str, entry: str, exit_: str, road, length: float, lanes: int, lane_in: int,
                   lane_out: int, change_at: float) -> Piece:
    """Straight multi-lane road; the route changes from ``lane_in`` to ``lane_out`` starting at ``change_at`` m."""
    w = float(road.lane_width_m)
    defs = []
    for j in range(lanes):
        off = (j - lane_in) * w
        left = ("centre" if road.oncoming_lanes > 0 else "solid") if j == 0 else "dashed"
        right = "solid" if j == lanes - 1 else "dashed"
        defs.append(LaneDef(entry, exit_, ("straight", (0.0, off), (length, off)), w, left, right, True, True))
    for i in range(int(road.oncoming_lanes)):
        off = (-lane_in - 1 - i) * w
        left = "centre" if i == 0 else "dashed"
        right = "solid" if i == road.oncoming_lanes - 1 else "dashed"
        defs.append(LaneDef(f"{prefix}_o_in", f"{prefix}_o_out", ("straight", (length, off), (0.0, off)), w,
                            left, right, False, True))
    spacing = float(road.sample_spacing_m)
    s = np.linspace(0.0, length, max(2, int(math.ceil(length / spacing)) + 1))
    shift = (lane_out - lane_in) * w
    change_len = float(road.lane_change_length_m) * max(1, abs(lane_out - lane_in))
    u = np.clip((s - change_at) / change_len, 0.0, 1.0)
    lateral = shift * (0.5 - 0.5 * np.cos(np.pi * u))
    points = np.stack([s, lateral], axis=1)
    options = np.full(len(s), LANEFOLLOW, dtype=np.int64)
    if lane_out != lane_in:
        changing = (s >= change_at) & (s <= change_at + change_len)
        options[changing] = CHANGELANELEFT if lane_out < lane_in else CHANGELANERIGHT
        manoeuvre = Manoeuvre("lane_change", "L" if lane_out < lane_in else "R", change_at, change_at + change_len)
    else:
        manoeuvre = Manoeuvre("follow", "", 0.0, length)
    return Piece(defs, points, options, np.zeros(len(s), dtype=bool), (length, shift, 0.0), manoeuvre,
                 exit_node=exit_)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    p = np.asarray(points, dtype=np.float64)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)


def _junction_piece(prefix: str, entry: str, road, turn: str, arms: tuple[float, ...],
                    signalised: bool = False) -> Piece:
    """Intersection with one lane per direction on each arm; the ego arrives on the arm at 180 deg (centre frame).

    Arm angles are directions from the box centre (radians, highway-env convention): pi = where the ego comes
    from, pi/2 its right, 0 straight ahead, -pi/2 its left. Traffic connectors go straight through; the ego's arm
    has all its turning connectors, so the network is the same whatever the instructed turn (only the route
    differs), which the instruction-following family relies on.
    """
    w, b = float(road.lane_width_m), float(road.junction_half_size_m)
    approach, arm_len = float(road.approach_length_m), float(road.arm_length_m)
    centre = np.array([approach + b, -w / 2.0])  # box centre in piece-local coordinates
    target_arm = {"L": -math.pi / 2, "R": math.pi / 2, "S": 0.0}[turn]

    def arm_key(theta: float) -> int:
        return int(round(math.degrees(theta))) % 360

    def to_local(p_centre: np.ndarray) -> tuple[float, float]:
        q = np.asarray(p_centre) + centre
        return float(q[0]), float(q[1])

    defs: list[LaneDef] = []
    lanes_by_role: dict[str, LaneDef] = {}
    lights: list[dict] = []
    for theta in arms:
        k = arm_key(theta)
        rot = theta - math.pi  # rotation that maps the 180-deg arm onto this one
        ego_arm = k == 180
        length = approach if ego_arm else arm_len
        in_a, in_b = _rotate(np.array([[-b - length, w / 2], [-b, w / 2]]), rot)
        out_a, out_b = _rotate(np.array([[-b, -w / 2], [-b - length, -w / 2]]), rot)
        in_start = entry if ego_arm else f"{prefix}_a{k}_far"
        lane_in = LaneDef(in_start, f"{prefix}_a{k}_near", ("straight", to_local(in_a), to_local(in_b)), w,
                          "centre", "solid", ego_arm, not ego_arm)
        lane_out = LaneDef(f"{prefix}_a{k}_exit", f"{prefix}_a{k}_end", ("straight", to_local(out_a), to_local(out_b)), w,
                           "centre", "solid", abs(theta - target_arm) < 1e-6, True)
        defs += [lane_in, lane_out]
        lanes_by_role[f"in{k}"], lanes_by_role[f"out{k}"] = lane_in, lane_out
        if signalised:
            heading = math.atan2(in_b[1] - in_a[1], in_b[0] - in_a[0])
            lights.append({"arm": k, "group": 0 if k in (0, 180) else 1, "stop": to_local(in_b), "heading": heading,
                           "start_node": in_start, "end_node": f"{prefix}_a{k}_near", "width": w})
    present = {arm_key(t) for t in arms}
    # Straight-through connectors for every arm whose opposite arm exists.
    for theta in arms:
        k, opposite = arm_key(theta), arm_key(theta + math.pi)
        if opposite not in present:
            continue
        rot = theta - math.pi
        a, c = _rotate(np.array([[-b, w / 2], [b, w / 2]]), rot)
        lane = LaneDef(f"{prefix}_a{k}_near", f"{prefix}_a{opposite}_exit", ("straight", to_local(a), to_local(c)),
                       w, "none", "none", k == 180 and turn == "S", True, junction=True)
        defs.append(lane)
        lanes_by_role[f"conn{k}_{opposite}"] = lane
    # The ego's turning connectors (from the 180-deg arm), whichever turn the route takes.
    if 90 in present:
        r = b - w / 2
        lanes_by_role["connR"] = LaneDef(f"{prefix}_a180_near", f"{prefix}_a90_exit",
                                         ("arc", to_local(np.array([-b, b])), r, -math.pi / 2, 0.0, True), w,
                                         "none", "none", turn == "R", False, junction=True)
        defs.append(lanes_by_role["connR"])
    if 270 in present:
        r = b + w / 2
        lanes_by_role["connL"] = LaneDef(f"{prefix}_a180_near", f"{prefix}_a270_exit",
                                         ("arc", to_local(np.array([-b, -b])), r, math.pi / 2, 0.0, False), w,
                                         "none", "none", turn == "L", False, junction=True)
        defs.append(lanes_by_role["connL"])
    conn = lanes_by_role["conn180_0"] if turn == "S" else lanes_by_role[f"conn{turn}"]
    spacing = float(road.sample_spacing_m)
    parts = [
        (sample_lane(lanes_by_role["in180"].build(), spacing), LANEFOLLOW, False),
        (sample_lane(conn.build(), spacing), TURN_OPTION[turn], True),
        (sample_lane(lanes_by_role[f"out{arm_key(target_arm)}"].build(), spacing), LANEFOLLOW, False),
    ]
    points, options, junction = _concat(parts)
    s = _arc_length(points)
    inside = np.flatnonzero(junction)
    kind = ("light_turn" if signalised else "turn") if len(arms) == 4 else "tjunction"
    manoeuvre = Manoeuvre(kind, turn, float(s[inside[0]]), float(s[inside[-1]]))
    e = b + float(road.junction_fillet_m)  # the paved area flares a little beyond the box (rounded kerbs)
    box = np.array([[-e, -e], [e, -e], [e, e], [-e, e]]) + centre
    barriers = []
    if arm_key(0.0) not in present:  # T-junction: the far side of the box is a road edge
        barriers.append(np.array([to_local(np.array([b, -b])), to_local(np.array([b, b]))]))
    out_lane = lanes_by_role[f"out{arm_key(target_arm)}"].build()
    end = out_lane.position(out_lane.length, 0.0)
    pose = (float(end[0]), float(end[1]), float(out_lane.heading_at(out_lane.length)))
    return Piece(defs, points, options, junction, pose, manoeuvre, [box], barriers,
                 exit_node=f"{prefix}_a{arm_key(target_arm)}_end", lights=lights)


def intersection_piece(prefix: str, entry: str, road, turn: str, signalised: bool = False) -> Piece:
    """4-way intersection; ``signalised`` adds a traffic light on every approach (LMDrive's Turn-03 family)."""
    if turn not in ("L", "R", "S"):
        raise ConfigError(f"an intersection turn is L, R or S (got {turn!r})")
    return _junction_piece(prefix, entry, road, turn, (math.pi, math.pi / 2, 0.0, -math.pi / 2), signalised)


def tjunction_piece(prefix: str, entry: str, road, turn: str) -> Piece:
    if turn not in ("L", "R"):
        raise ConfigError(f"a T-junction approached on its stem has no straight exit (got {turn!r})")
    return _junction_piece(prefix, entry, road, turn, (math.pi, math.pi / 2, -math.pi / 2))


def roundabout_piece(prefix: str, entry: str, road, exit_number: int) -> Piece:
    """Four-arm roundabout driven counter-clockwise seen from above (right-hand traffic); exits 1/2/3 = R/S/L."""
    if exit_number not in (1, 2, 3):
        raise ConfigError(f"a roundabout exit is 1, 2 or 3 (got {exit_number!r})")
    w = float(road.lane_width_m)
    ring_r, entry_r = float(road.roundabout_radius_m), float(road.roundabout_entry_radius_m)
    flare = w + float(road.roundabout_flare_m)  # entries and exits are flared, as real ones are
    approach, arm_len = float(road.approach_length_m), float(road.arm_length_m)
    sin_beta = (entry_r + w / 2) / (entry_r + ring_r)
    if not 0.0 < sin_beta < math.sqrt(0.5):
        raise ConfigError("roundabout radii give no tangent entry: need (entry_r + w/2) < 0.707 (entry_r + ring_r)")
    beta = math.asin(sin_beta)
    gamma = math.pi / 2 - beta
    # 180-deg arm, centre frame: entry arc from p0 (heading 0) turning right onto the ring at phase pi - beta.
    p1 = ring_r * np.array([math.cos(math.pi - beta), math.sin(math.pi - beta)])
    q = p1 - entry_r * np.array([math.sin(gamma), -math.cos(gamma)])
    p0 = q - np.array([0.0, entry_r])
    centre = np.array([approach, 0.0]) - p0

    def to_local(p_centre: np.ndarray) -> tuple[float, float]:
        v = np.asarray(p_centre) + centre
        return float(v[0]), float(v[1])

    defs: list[LaneDef] = []
    thetas = [math.pi - k * math.pi / 2 for k in range(4)]
    lanes: dict[str, LaneDef] = {}
    for k, theta in enumerate(thetas):
        rot = theta - math.pi
        length = approach if k == 0 else arm_len
        in_a = _rotate(p0 - np.array([length, 0.0]), rot)
        in_b = _rotate(p0, rot)
        in_start = entry if k == 0 else f"{prefix}_a{k}_far"
        lanes[f"in{k}"] = LaneDef(in_start, f"{prefix}_a{k}_near", ("straight", to_local(in_a), to_local(in_b)), w,
                                  "centre", "solid", k == 0, k != 0)
        entry_centre = _rotate(q, rot)
        lanes[f"entry{k}"] = LaneDef(f"{prefix}_a{k}_near", f"{prefix}_J{k}",
                                     ("arc", to_local(entry_centre), entry_r, -math.pi / 2 + rot,
                                      -math.pi / 2 + gamma + rot, True), flare, "none", "none", k == 0, False,
                                     junction=True)
        # Exit: mirror image of the entry about the arm axis, driven outwards.
        exit_centre = _rotate(np.array([q[0], -q[1]]), rot)
        lanes[f"exit{k}"] = LaneDef(f"{prefix}_L{k}", f"{prefix}_a{k}_exit",
                                    ("arc", to_local(exit_centre), entry_r, math.pi / 2 - gamma + rot,
                                     math.pi / 2 + rot, True), flare, "none", "none", k == exit_number, False,
                                    junction=True)
        out_a = _rotate(np.array([p0[0], -p0[1]]), rot)
        out_b = _rotate(np.array([p0[0] - arm_len, -p0[1]]), rot)
        lanes[f"out{k}"] = LaneDef(f"{prefix}_a{k}_exit", f"{prefix}_a{k}_end", ("straight", to_local(out_a), to_local(out_b)),
                                   w, "centre", "solid", k == exit_number, True)
        # Ring: passing this arm (L_k -> J_k), then on to the next arm (J_k -> L_{k+1}); phases decrease.
        ring_centre = to_local(np.zeros(2))
        lanes[f"pass{k}"] = LaneDef(f"{prefix}_L{k}", f"{prefix}_J{k}",
                                    ("arc", ring_centre, ring_r, theta + beta, theta - beta, False), w, "solid",
                                    "none", 0 < k < exit_number, True, junction=True)
        lanes[f"ring{k}"] = LaneDef(f"{prefix}_J{k}", f"{prefix}_L{(k + 1) % 4}",
                                    ("arc", ring_centre, ring_r, theta - beta, theta - math.pi / 2 + beta, False), w,
                                    "solid", "none", k < exit_number, True, junction=True)
    defs = list(lanes.values())
    spacing = float(road.sample_spacing_m)
    turn = {1: RIGHT, 2: STRAIGHT, 3: LEFT}[exit_number]
    parts = [(sample_lane(lanes["in0"].build(), spacing), LANEFOLLOW, False),
             (sample_lane(lanes["entry0"].build(), spacing), turn, True)]
    for k in range(exit_number):
        parts.append((sample_lane(lanes[f"ring{k}"].build(), spacing), turn, True))
        if k + 1 < exit_number:
            parts.append((sample_lane(lanes[f"pass{k + 1}"].build(), spacing), turn, True))
    parts.append((sample_lane(lanes[f"exit{exit_number}"].build(), spacing), turn, True))
    parts.append((sample_lane(lanes[f"out{exit_number}"].build(), spacing), LANEFOLLOW, False))
    points, options, junction = _concat(parts)
    s = _arc_length(points)
    inside = np.flatnonzero(junction)
    manoeuvre = Manoeuvre("roundabout", str(exit_number), float(s[inside[0]]), float(s[inside[-1]]))
    out_lane = lanes[f"out{exit_number}"].build()
    end = out_lane.position(out_lane.length, 0.0)
    pose = (float(end[0]), float(end[1]), float(out_lane.heading_at(out_lane.length)))
    # The central island is not drivable; the ring lanes themselves are the drivable junction area.
    return Piece(defs, points, options, junction, pose, manoeuvre, exit_node=f"{prefix}_a{exit_number}_end")
