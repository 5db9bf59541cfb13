"""Label every frame of every route of a dataset root and compare with ``gt_command`` (``lad-data label``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from data_tools.labeling import (
    LabelingConfig,
    confusion_matrix,
    gt_command_labels,
    lateral_labels,
    longitudinal_labels,
    plot_confusion,
)
from data_tools.lmdrive_source import DatasetRoot, SourceError, load_measurements, open_route
from data_tools.samples import RouteArrays


def label_routes(src, out_dir, cfg: LabelingConfig, progress: bool = True) -> dict:
    """Write ``labels.jsonl`` (one route per line), ``confusion.json`` and ``confusion.png``; return the summary."""
    from tqdm import tqdm

    root = DatasetRoot(src)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = root.route_index()
    matrix = np.zeros((6, 7), dtype=np.int64)
    skipped: dict[str, str] = {}
    frames = 0
    with open(out / "labels.jsonl", "w") as f:
        for name in tqdm(sorted(index), desc="label", unit="route", disable=not progress):
            try:
                route = open_route(index[name], frames=(), measurements=True)
                arrays = RouteArrays(load_measurements(route), cfg)
            except SourceError as exc:
                skipped[name] = exc.reason
                continue
            lateral = lateral_labels(arrays.gps, arrays.theta, arrays.is_junction, cfg)
            longitudinal = longitudinal_labels(arrays.speed, cfg)
            matrix += confusion_matrix(arrays.gt_command, lateral)
            frames += arrays.n
            f.write(json.dumps({"route": name, "lateral_action": lateral.tolist(),
                                "longitudinal_action": longitudinal.tolist(),
                                "gt_command_action": gt_command_labels(arrays.gt_command).tolist()}) + "\n")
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
    (out / "confusion.json").write_text(json.dumps(summary, indent=1))
    plot_confusion(matrix, out / "confusion.png")
    return summary
