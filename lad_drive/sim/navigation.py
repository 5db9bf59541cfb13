"""Navigation instructions along a route: LMDrive rule names and ids per route stretch, planned in arc length.

The recorder turns the stretches into frame segments (``navigation_instruction_list.txt``); the closed loop asks
which stretch the ego is on. Only ids and arguments are produced here; text comes from ``InstructionTable``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lad_drive.sim.pieces import Manoeuvre

# (rule, instruction id) per manoeuvre; "-dis" variants carry the distance [x] to the manoeuvre in metres.
PLAIN: dict[tuple[str, str], tuple[str, int]] = {
    ("turn", "L"): ("Turn-02-L", 4), ("turn", "R"): ("Turn-02-R", 5), ("turn", "S"): ("Turn-02-S", 6),
    ("light_turn", "L"): ("Turn-03-L", 10), ("light_turn", "R"): ("Turn-03-R", 11),
    ("light_turn", "S"): ("Turn-03-S", 12),
    ("tjunction", "L"): ("Turn-04-L", 16), ("tjunction", "R"): ("Turn-04-R", 17),
    ("roundabout", "1"): ("Turn-05-1", 22), ("roundabout", "2"): ("Turn-05-2", 23),
    ("roundabout", "3"): ("Turn-05-3", 24),
    ("lane_change", "L"): ("Follow-01-L", 34), ("lane_change", "R"): ("Follow-01-R", 35),
}
DISTANCE: dict[tuple[str, str], tuple[str, int]] = {
    ("turn", "L"): ("Turn-02-L-dis", 7), ("turn", "R"): ("Turn-02-R-dis", 8), ("turn", "S"): ("Turn-02-S-dis", 9),
    ("light_turn", "L"): ("Turn-03-L-dis", 13), ("light_turn", "R"): ("Turn-03-R-dis", 14),
    ("light_turn", "S"): ("Turn-03-S-dis", 15),
    ("tjunction", "L"): ("Turn-04-L-dis", 19), ("tjunction", "R"): ("Turn-04-R-dis", 20),
    ("lane_change", "L"): ("Follow-01-L-dis", 36), ("lane_change", "R"): ("Follow-01-R-dis", 37),
}
FOLLOW_PLAIN = (("Follow-02-s1", 38), ("Follow-03-s1", 42))
FOLLOW_DISTANCE = (("Follow-02-s1-dis", 40), ("Follow-03-s1-dis", 44))
NOTICE_BRAKING = ("Notice-03", 52)  # "the vehicle ahead brakes sharply"
NOTICE_LIGHT = {0: ("Notice-08-R", 57), 2: ("Notice-08-G", 58), 1: ("Notice-08-Y", 59)}  # by light state
NOTICE_CROSSING = {"pedestrian": ("Notice-01", 50), "cyclist": ("Notice-02", 51)}
# Misleading instructions (LMDrive's agent gives one on an instruction change with p = 0.2, for 20 steps): one the
# road cannot satisfy where it is given.
MISLEADING_STRAIGHT = ("Turn-02-S", 6)  # at a T-junction: there is no straight on
MISLEADING_LANE = {"L": ("Follow-01-L", 34), "R": ("Follow-01-R", 35)}  # towards a side with no lane of ours


@dataclass(frozen=True)
class Stretch:
    """One instruction over route arc lengths [start_s, end_s)."""

    start_s: float
    end_s: float
    rule: str
    instruction_id: int
    args: tuple = ()


def plan_instructions(manoeuvres: list[Manoeuvre], route_length: float, rng: np.random.Generator,
                      lead_m: tuple[float, float] = (15.0, 25.0), tail_m: float = 6.0,
                      distance_prob: float = 0.5) -> list[Stretch]:
    """Cover [0, route_length] with stretches: each manoeuvre from ``lead`` m before it to ``tail`` m after it,
    follow instructions in between. Deterministic in ``rng``."""
    stretches: list[Stretch] = []
    cursor = 0.0
    for m in manoeuvres:
        if m.kind == "follow":
            continue
        start = max(cursor, m.start_s - float(rng.uniform(*lead_m)))
        end = min(route_length, m.end_s + tail_m)
        if start > cursor + 1.0:
            stretches.append(_follow(cursor, start, rng, distance_prob))
        key = (m.kind, m.option)
        if key in DISTANCE and rng.random() < distance_prob:
            rule, iid = DISTANCE[key]
            args = (int(round(max(1.0, m.start_s - start))),)
        else:
            rule, iid = PLAIN[key]
            args = ()
        stretches.append(Stretch(start, end, rule, iid, args))
        cursor = end
    if route_length > cursor + 1.0:
        stretches.append(_follow(cursor, route_length, rng, distance_prob))
    if not stretches:
        stretches.append(_follow(0.0, route_length, rng, distance_prob))
    return stretches


def _follow(start: float, end: float, rng: np.random.Generator, distance_prob: float) -> Stretch:
    variant = int(rng.integers(len(FOLLOW_PLAIN)))
    if rng.random() < distance_prob:
        rule, iid = FOLLOW_DISTANCE[variant]
        return Stretch(start, end, rule, iid, (int(round(end - start)),))
    rule, iid = FOLLOW_PLAIN[variant]
    return Stretch(start, end, rule, iid, ())


def misleading_instruction(rule: str, lane_id: int, lanes: int) -> tuple[str, int] | None:
    """(rule, id) of an instruction the road cannot satisfy while the true one is ``rule`` and the ego drives in
    lane ``lane_id`` of the ``lanes`` lanes of its direction (ids grow to the right): "go straight" towards a
    T-junction, else a lane change towards a side with no lane of its direction (the oncoming lanes or the road
    edge); None in a middle lane, where both lane changes are possible."""
    if rule.startswith("Turn-04"):
        return MISLEADING_STRAIGHT
    if lane_id == 0:
        return MISLEADING_LANE["L"]
    if lane_id == lanes - 1:
        return MISLEADING_LANE["R"]
    return None


def stretch_at(stretches: list[Stretch], s: float) -> int:
    """Index of the stretch the ego is on at arc length ``s`` (the last one past the end)."""
    for i, st in enumerate(stretches):
        if s < st.end_s:
            return i
    return len(stretches) - 1


def frame_segments(stretches: list[Stretch], progress_per_frame: np.ndarray, min_frames: int) -> list[dict]:
    """Stretches -> frame segments ``{start_frame, end_frame, stretch}``; segments under ``min_frames`` are dropped
    (LMDrive clips are 32..512 frames). ``progress_per_frame`` is the ego's route arc length at each frame."""
    out = []
    n = len(progress_per_frame)
    for st in stretches:
        inside = np.flatnonzero((progress_per_frame >= st.start_s) & (progress_per_frame < st.end_s))
        if len(inside) == 0:
            continue
        start, end = int(inside[0]), int(inside[-1])
        if st is stretches[-1]:
            end = n - 1
        if end - start + 1 >= min_frames:
            out.append({"start_frame": start, "end_frame": end, "stretch": st})
    return out
