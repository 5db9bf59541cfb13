"""Label every frame of every route of a dataset root and compare with ``gt_command`` (``lad-data label``).

Routes of the embedded world also carry the route plan ahead of the car (``future_waypoints``: the planned route
points, one per metre, each with its RoadOption). From it :func:`planned_manoeuvre_labels` reads the exact
manoeuvre within the planning horizon, and the report gives the per-class agreement of the geometric labeller
and of ``gt_command`` with it (``agreement_with_plan``): the check that the labels mean the manoeuvre.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from data_tools.labeling import (
    LANEFOLLOW,
    LabelingConfig,
    confusion_matrix,
    gt_command_labels,
    lateral_labels,
    longitudinal_labels,
    plot_confusion,
)
from data_tools.lmdrive_source import DatasetRoot, SourceError, load_measurements, open_route
from data_tools.samples import RouteArrays, perturbation_shaped
from lad_drive.constants import LATERAL_ACTIONS, road_option_to_lateral_action


def planned_manoeuvre_labels(measurements: list[dict], horizon_m: float) -> np.ndarray | None:
    """Per frame: the first manoeuvre other than LANEFOLLOW among the planned route points within ``horizon_m``
    ahead (the route's own RoadOption, i.e. the exact manoeuvre), else LANEFOLLOW; -1 where a frame has no plan.
    ``None`` when the route carries no plan at all (LMDrive data)."""
    labels = np.full(len(measurements), -1, dtype=np.int64)
    seen = False
    for t, m in enumerate(measurements):
        plan = m.get("future_waypoints")
        if not isinstance(plan, list) or not plan or len(plan[0]) < 3:
            continue
        seen = True
        points = np.asarray([p[:2] for p in plan], dtype=np.float64)
        ahead = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        options = [road_option_to_lateral_action(int(p[2])) for p in plan]
        labels[t] = next((o for o, d in zip(options, ahead) if d <= horizon_m and o not in (-1, LANEFOLLOW)),
                         LANEFOLLOW)
    return labels if seen else None


def agreement_by_class(reference: np.ndarray, labels: np.ndarray) -> dict:
    """Per reference class: share of its frames that ``labels`` gives the same class (frames with either
    unknown are left out), plus the overall share and the frame counts."""
    reference, labels = np.asarray(reference), np.asarray(labels)
    known = (reference >= 0) & (labels >= 0)
    out = {"overall": float((reference[known] == labels[known]).mean()) if known.any() else None,
           "frames": int(known.sum()), "per_class": {}, "counts": {}}
    for k, name in enumerate(LATERAL_ACTIONS):
        rows = known & (reference == k)
        out["counts"][name] = int(rows.sum())
        out["per_class"][name] = float((labels[rows] == k).mean()) if rows.any() else None
    return out


def label_routes(src, out_dir, cfg: LabelingConfig, progress: bool = True) -> dict:
    """Write ``labels.jsonl`` (one route per line), ``confusion.json`` and ``confusion.png``; return the summary."""
    from tqdm import tqdm

    root = DatasetRoot(src)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = root.route_index()
    matrix = np.zeros((6, 7), dtype=np.int64)
    skipped: dict[str, str] = {}
    frames = unlabelled = 0
    planned, geometric, commanded = [], [], []
    with open(out / "labels.jsonl", "w") as f:
        for name in tqdm(sorted(index), desc="label", unit="route", disable=not progress):
            try:
                route = open_route(index[name], frames=(), measurements=True)
                measurements = load_measurements(route)
                arrays = RouteArrays(measurements, cfg)
            except SourceError as exc:
                skipped[name] = exc.reason
                continue
            lateral = lateral_labels(arrays.gps, arrays.theta, arrays.is_junction, cfg)
            longitudinal = longitudinal_labels(arrays.speed, cfg)
            matrix += confusion_matrix(arrays.gt_command, lateral)
            frames += arrays.n
            record = {"route": name, "lateral_action": lateral.tolist(),
                      "longitudinal_action": longitudinal.tolist(),
                      "gt_command_action": gt_command_labels(arrays.gt_command).tolist()}
            plan = planned_manoeuvre_labels(measurements, cfg.turn_horizon_m)
            if plan is not None:
                record["planned_manoeuvre"] = plan.tolist()
                # Frames the learner shaped (on-policy drives) carry no label in the shards: they are not measured either.
                kept = ~perturbation_shaped(arrays.perturbed, np.arange(arrays.n)).any(axis=1)
                unlabelled += int((~kept).sum())
                planned.append(plan[kept])
                geometric.append(lateral[kept])
                commanded.append(gt_command_labels(arrays.gt_command)[kept])
            f.write(json.dumps(record) + "\n")
    labelled = int(matrix[:, :-1].sum())
    summary = {
        "routes": len(index) - len(skipped),
        "frames": frames,
        "skipped_routes": skipped,
        "confusion": {"rows": "gt_command - 1 (0..5)", "columns": "geometric label 0..5, then unknown",
                      "matrix": matrix.tolist()},
        "agreement": float(np.trace(matrix[:, :-1]) / labelled) if labelled else None,
        "config": cfg.__dict__,
    }
    if planned:
        plan_all = np.concatenate(planned)
        summary["agreement_with_plan"] = {
            "reference": f"the route plan's manoeuvre within turn_horizon_m = {cfg.turn_horizon_m} m",
            "geometric": agreement_by_class(plan_all, np.concatenate(geometric)),
            "gt_command": agreement_by_class(plan_all, np.concatenate(commanded)),
            "routes": len(planned),
            "frames_without_label": unlabelled,
        }
    (out / "confusion.json").write_text(json.dumps(summary, indent=1))
    plot_confusion(matrix, out / "confusion.png")
    return summary


def agreement_table(summary: dict) -> str:
    """The per-class agreement with the route plan as a printable table (empty without a plan)."""
    plan = summary.get("agreement_with_plan")
    if not plan:
        return ""
    rows = [f"{'class':<16} {'frames':>7} {'geometric':>10} {'gt_command':>11}"]
    for name in LATERAL_ACTIONS:
        g, c = plan["geometric"]["per_class"][name], plan["gt_command"]["per_class"][name]
        fmt = lambda v: "-" if v is None else f"{v:.1%}"  # noqa: E731
        rows.append(f"{name:<16} {plan['geometric']['counts'][name]:>7} {fmt(g):>10} {fmt(c):>11}")
    rows.append(f"{'overall':<16} {plan['geometric']['frames']:>7} {plan['geometric']['overall']:>10.1%} "
                f"{plan['gt_command']['overall']:>11.1%}")
    if plan.get("frames_without_label"):
        rows.append(f"({plan['frames_without_label']} frames shaped by the learner (on-policy drives) carry no label, not counted)")
    return "\n".join(rows)
