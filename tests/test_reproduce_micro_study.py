"""End to end on a micro study: the study driver trains, evaluates (the library calls behind the CLIs) and fills a
results page, and the notebook reads it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_micro_study_fills_the_results_page_and_the_notebook_reads_it(lad_env):
    from lad_drive.reproduce.config import load_study_config
    from lad_drive.reproduce.driver import run_study

    doc = lad_env / "results.md"
    shutil.copy(REPO / "docs" / "results.md", doc)
    cfg = load_study_config("quick", [
        "tables.table3.rows=[[table3_lat_ego,LAD-Drive]]", "tables.table4.rows=[[table4_d4096_bypass,bypass]]",
        f"results_doc={doc}", f"figures_subdir={lad_env / 'figures'}", "openloop_max_batches=1",
    ])
    study = lad_env / "study"
    summary = run_study(cfg, study_dir=study)
    assert summary["failures"] == []
    cells = summary["tables"]["table3"]["rows"][0]["cells"]
    assert cells["ADE (m)"][2] == 1 and cells["tiny DS"][2] == 1  # one seed with open- and closed-loop results
    text = doc.read_text()
    assert "not LangAuto" in text and "| LAD-Drive | `table3_lat_ego` | 1 |" in text
    assert {"anchors.png", "calibration.png", "counterfactual.png"} <= {p.name for p in (lad_env / "figures").iterdir()}
    mm = json.loads((study / "runs" / "table3_lat_ego_s1" / "eval" / "multimodal.json").read_text())
    assert mm["count"] > 0 and abs(sum(mm["rates"].values()) - 1.0) < 1e-9

    from test_notebooks import _execute

    nb = _execute("results.ipynb", {"LAD_RESULTS_DIR": str(study)}, lad_env)
    images = sum(1 for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
    assert images >= 3  # calibration, crossroads outcomes, at least one qualitative panel
