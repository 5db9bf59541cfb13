"""CARLA leaderboard-1.0 route records, penalties and results files (the format LangAuto runs write).

One results file = one run of a route suite. We write exactly the structure of leaderboard 1.0's
``StatisticsManager`` (``_checkpoint.records[*]``, ``_checkpoint.global_record``, ``progress``, top-level
``values``/``labels``/``entry_status``/``eligible``) so ``lad-eval summarize`` reads embedded-world runs and real
CARLA LangAuto runs alike. The penalty factors and the per-km formula are the benchmark's definition, not
tunables; they are constants here (source: ``leaderboard/utils/statistics_manager.py``, leaderboard 1.0).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lad_drive.atomic import write_json_atomic
from lad_drive.constants import LB1_INFRACTION_KEYS
from lad_drive.errors import CommandError

INFRACTION_KEYS = LB1_INFRACTION_KEYS  # the leaderboard-1.0 record keys (lad_drive/constants.py)
# Paper Table 2 column names for the keys above.
INFRACTION_SHORT: dict[str, str] = {
    "collisions_pedestrian": "CP",
    "collisions_vehicle": "CV",
    "collisions_layout": "CL",
    "red_light": "RL",
    "stop_infraction": "SS",
    "outside_route_lanes": "Off",
    "route_dev": "RD",
    "route_timeout": "TO",
    "vehicle_blocked": "AB",
}
# Multiplicative penalty per event. outside_route_lanes is x (1 - pct/100); route_dev, route_timeout and
# vehicle_blocked end the route without a factor.
PENALTY_FACTORS: dict[str, float] = {
    "collisions_pedestrian": 0.50,
    "collisions_vehicle": 0.60,
    "collisions_layout": 0.65,
    "red_light": 0.70,
    "stop_infraction": 0.80,
}
# leaderboard 1.0 floors the per-route "km" of its infraction rates at 1 m.
MIN_RATE_KM = 0.001

LABELS: tuple[str, ...] = (
    "Avg. driving score",
    "Avg. route completion",
    "Avg. infraction penalty",
    "Collisions with pedestrians",
    "Collisions with vehicles",
    "Collisions with layout",
    "Red lights infractions",
    "Stop sign infractions",
    "Off-road infractions",
    "Route deviations",
    "Route timeouts",
    "Agent blocked",
)

STATUS_COMPLETED = "Completed"
STATUS_FAILED = "Failed"
STATUS_STARTED = "Started"
# Failure reasons leaderboard 1.0 appends as "Failed - <reason>".
FAILURE_DEVIATED = "Agent deviated from the route"
FAILURE_BLOCKED = "Agent got blocked"
FAILURE_TIMEOUT = "Agent timed out"


def is_known_status(status: object) -> bool:
    """Statuses a finished leaderboard-1.0 route can have: "Completed", "Failed" or "Failed - <reason>"."""
    if not isinstance(status, str):
        return False
    return status in (STATUS_COMPLETED, STATUS_FAILED) or status.startswith(STATUS_FAILED + " - ")


@dataclass(frozen=True)
class InfractionEvent:
    """One traffic event of a route: its record key, the leaderboard-style message, and (outside lanes) a %."""

    key: str
    message: str
    percentage: float | None = None

    def __post_init__(self):
        if self.key not in INFRACTION_KEYS:
            raise ValueError(f"unknown infraction key {self.key!r}; expected one of {INFRACTION_KEYS}")
        if self.key == "outside_route_lanes" and self.percentage is None:
            raise ValueError("an outside_route_lanes event needs its percentage of the completed route")

    def factor(self) -> float:
        if self.key == "outside_route_lanes":
            return 1.0 - float(self.percentage) / 100.0
        return PENALTY_FACTORS.get(self.key, 1.0)


def penalty(events: Iterable[InfractionEvent]) -> float:
    """The infraction score IS of a route: the product of the event factors."""
    score = 1.0
    for event in events:
        score *= event.factor()
    return score


@dataclass
class RouteOutcome:
    """What a simulator run of one route produced, before scoring."""

    route_id: str
    index: int
    route_length: float  # metres along the planned route
    route_completion: float  # percent of the route driven (0..100)
    completed: bool
    events: list[InfractionEvent] = field(default_factory=list)
    failure: str = ""  # e.g. FAILURE_DEVIATED; empty when completed or stopped without a reason
    duration_game: float = 0.0
    duration_system: float = 0.0
    extra_meta: dict = field(default_factory=dict)


def route_record(outcome: RouteOutcome) -> dict:
    """A leaderboard-1.0 route record: RC = 100 on completion, IS = product of penalties, DS = RC · IS."""
    score_route = 100.0 if outcome.completed else float(outcome.route_completion)
    score_penalty = penalty(outcome.events)
    infractions = {key: [] for key in INFRACTION_KEYS}
    for event in outcome.events:
        infractions[event.key].append(event.message)
    if outcome.completed:
        status = STATUS_COMPLETED
    else:
        status = STATUS_FAILED + (f" - {outcome.failure}" if outcome.failure else "")
    meta = {
        "duration_system": float(outcome.duration_system),
        "duration_game": float(outcome.duration_game),
        "route_length": float(outcome.route_length),
    }
    meta.update(outcome.extra_meta)
    return {
        "route_id": outcome.route_id,
        "index": int(outcome.index),
        "status": status,
        "infractions": infractions,
        "scores": {
            "score_route": score_route,
            "score_penalty": score_penalty,
            "score_composed": max(score_route * score_penalty, 0.0),
        },
        "meta": meta,
    }


def lb1_route_km(record: Mapping) -> float:
    """leaderboard 1.0's per-route distance: score_route (a percentage!) · length / 1000, floored at 1 m.

    Because score_route is 0..100, rates computed with it are 100x too small; see :func:`driven_km`.
    """
    return max(float(record["scores"]["score_route"]) * float(record["meta"]["route_length"]) / 1000.0, MIN_RATE_KM)


def driven_km(record: Mapping) -> float:
    """Kilometres actually driven on a route: (RC / 100) · length / 1000."""
    return float(record["scores"]["score_route"]) / 100.0 * float(record["meta"]["route_length"]) / 1000.0


def global_record(records: list[Mapping], total_routes: int) -> dict:
    """``_checkpoint.global_record`` as leaderboard 1.0 computes it.

    Scores are sums over the records divided by ``total_routes``; each infraction value is
    Σ_routes count / (score_route · length / 1000) (the benchmark's quirk, kept for comparability).
    """
    scores = {"score_route": 0.0, "score_penalty": 0.0, "score_composed": 0.0}
    rates = {key: 0.0 for key in INFRACTION_KEYS}
    exceptions = []
    for record in records:
        for key in scores:
            scores[key] += float(record["scores"][key])
        km = lb1_route_km(record)
        for key in INFRACTION_KEYS:
            rates[key] += len(record["infractions"].get(key, [])) / km
        if record["status"] != STATUS_COMPLETED:
            exceptions.append([record["route_id"], record["index"], record["status"]])
    if total_routes > 0:
        scores = {key: value / float(total_routes) for key, value in scores.items()}
    meta = {"exceptions": exceptions} if exceptions else {}
    return {
        "route_id": -1,
        "index": -1,
        "status": STATUS_FAILED if exceptions else STATUS_COMPLETED,
        "infractions": rates,
        "scores": scores,
        "meta": meta,
    }


def entry_status(records: list[Mapping], progress: tuple[int, int]) -> tuple[str, bool]:
    """leaderboard 1.0's ``entry_status`` / ``eligible`` (any status mentioning "Agent" flags agent errors)."""
    done, total = progress
    if len(records) != total or done != total:
        return "Finished with missing data", False
    if any("Agent" in str(r.get("status", "")) for r in records):
        return "Finished with agent errors", True
    return "Finished", True


def results_document(records: list[Mapping], total_routes: int, sensors: list[str] | None = None,
                     extra: Mapping | None = None) -> dict:
    """The whole results file of a run: records, progress, global record, values/labels, entry status."""
    records = [dict(r) for r in records]
    progress = (len(records), int(total_routes))
    glob = global_record(records, total_routes)
    status, eligible = entry_status(records, progress)
    values = [glob["scores"]["score_composed"], glob["scores"]["score_route"], glob["scores"]["score_penalty"]]
    values += [glob["infractions"][key] for key in INFRACTION_KEYS]
    document = {
        "sensors": list(sensors or []),
        "values": [f"{v:.3f}" for v in values],
        "labels": list(LABELS),
        "entry_status": status,
        "eligible": eligible,
        "_checkpoint": {"progress": list(progress), "records": records, "global_record": glob},
    }
    if extra:
        document["lad_drive"] = dict(extra)
    return document


def write_results(path: str | Path, document: Mapping) -> Path:
    """Write a results file atomically (a crash never leaves half a JSON file), keys in the document's order."""
    return write_json_atomic(Path(path), document, indent=2, sort_keys=False)


@dataclass
class ResultsFile:
    """A parsed results file: the usable records plus every problem found (never silently dropped)."""

    path: Path
    records: list[dict]
    progress: tuple[int, int] | None
    problems: list[str]

    @property
    def partial(self) -> bool:
        return bool(self.problems)


# The range leaderboard 1.0 defines for each route score: RC and DS in percent, IS a product of factors in [0, 1].
SCORE_RANGES: dict[str, tuple[float, float]] = {
    "score_route": (0.0, 100.0),
    "score_penalty": (0.0, 1.0),
    "score_composed": (0.0, 100.0),
}
# Absolute slack on those bounds, so a score written as 100.00000000001 by float arithmetic is still accepted.
SCORE_RANGE_SLACK = 1e-6


def _is_number(value: object) -> bool:
    """A finite JSON number; booleans are ints in Python but never scores (``true`` would count as 1)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_count(value: object) -> bool:
    """A JSON integer that is not a boolean (``[true, true]`` is no progress)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _check_record(record: object, position: int, where: str) -> dict:
    """Validate the fields scoring needs; a malformed record is an error (there is nothing sound to report)."""
    if not isinstance(record, dict):
        raise CommandError(f"{where}: _checkpoint.records[{position}] is not an object")
    scores = record.get("scores")
    if not isinstance(scores, dict):
        raise CommandError(f"{where}: records[{position}] lacks the scores object")
    for key, (low, high) in SCORE_RANGES.items():
        value = scores.get(key)
        if not _is_number(value):
            raise CommandError(f"{where}: records[{position}].scores.{key} = {value!r} is not a finite number")
        if not low - SCORE_RANGE_SLACK <= value <= high + SCORE_RANGE_SLACK:
            raise CommandError(f"{where}: records[{position}].scores.{key} = {value!r} is outside [{low:g}, {high:g}]")
    meta = record.get("meta")
    length = meta.get("route_length") if isinstance(meta, dict) else None
    if not _is_number(length):
        raise CommandError(f"{where}: records[{position}].meta.route_length = {length!r} is not a finite number")
    if length < 0:
        raise CommandError(f"{where}: records[{position}].meta.route_length = {length!r} m is negative")
    infractions = record.get("infractions")
    if not isinstance(infractions, dict):
        raise CommandError(f"{where}: records[{position}] lacks the infractions object")
    for key in INFRACTION_KEYS:
        value = infractions.get(key, [])
        if not isinstance(value, list):
            raise CommandError(f"{where}: records[{position}].infractions.{key} is not a list")
    return record


def read_results(path: str | Path) -> ResultsFile:
    """Read and validate a leaderboard-1.0 results file.

    Malformed files (not JSON, no ``_checkpoint.records``, records without scores) raise :class:`CommandError`.
    Partial files (progress done ≠ total, fewer records than routes, routes still "Started" or with an unknown
    status) are returned with their problems listed, so callers report them as partial instead of averaging.
    """
    path = Path(path)
    if not path.is_file():
        raise CommandError(f"{path}: no such results file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CommandError(f"{path}: not a JSON results file ({exc})") from None
    checkpoint = data.get("_checkpoint") if isinstance(data, dict) else None
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("records"), list):
        raise CommandError(f"{path}: no _checkpoint.records list (not a leaderboard-1.0 results file)")
    records = [_check_record(r, i, str(path)) for i, r in enumerate(checkpoint["records"])]
    problems: list[str] = []

    progress = checkpoint.get("progress")
    parsed_progress: tuple[int, int] | None = None
    if isinstance(progress, list) and len(progress) == 2 and all(_is_count(p) for p in progress):
        parsed_progress = (progress[0], progress[1])
        done, total = parsed_progress
        if done != total:
            problems.append(f"progress {done}/{total}: the run did not finish")
        if len(records) != total:
            problems.append(f"{len(records)} records for {total} routes")
    else:
        problems.append("no valid _checkpoint.progress [done, total]; the number of routes is unknown")

    usable = []
    for i, record in enumerate(records):
        status = record.get("status")
        if status == STATUS_STARTED:
            problems.append(f"records[{i}] ({record.get('route_id')}) is still 'Started' and was left out")
        elif not is_known_status(status):
            problems.append(f"records[{i}] ({record.get('route_id')}) has an unknown status {status!r}; left out")
        else:
            usable.append(record)
    if not usable:
        raise CommandError(f"{path}: no finished route records to score")
    return ResultsFile(path=path, records=usable, progress=parsed_progress, problems=problems)
