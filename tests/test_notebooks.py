"""Both notebooks execute top to bottom on tiny data, so they never rot; they are stored without outputs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _execute(name: str, env: dict[str, str], cwd: Path) -> nbformat.NotebookNode:
    """Run a notebook in a fresh python3 kernel of this interpreter (``ipykernel`` is a dev dependency)."""
    from ipykernel.kernelspec import install

    kernels = cwd / "kernels"
    install(prefix=str(kernels), kernel_name="lad-test")  # a kernel spec pointing at sys.executable
    env = {**env, "JUPYTER_PATH": str(kernels / "share" / "jupyter")}
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        NotebookClient(nb, timeout=600, kernel_name="lad-test", resources={"metadata": {"path": str(cwd)}}).execute()
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return nb


def _text(nb) -> str:
    return "\n".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))


@pytest.mark.parametrize("name", ["dataset_tour.ipynb", "results.ipynb"])
def test_notebooks_are_stored_without_outputs(name):
    nb = json.loads((NOTEBOOKS / name).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(not c["outputs"] and c["execution_count"] is None for c in code)
    assert "Parameters" in "".join(code[0]["source"])


def test_dataset_tour_runs_on_generated_data(tmp_path):
    nb = _execute("dataset_tour.ipynb", {"LAD_TOUR_WORK_DIR": str(tmp_path / "tour"), "LAD_TOUR_DATA_DIR": ""},
                  tmp_path)
    text = _text(nb)
    assert "shards under" in text and "family" in text and "k = 8" in text
    images = sum(1 for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
    assert images == 5  # cameras, LiDAR BEV, action timelines, waypoints, anchors


def test_results_notebook_says_clearly_when_no_study_has_run(tmp_path):
    nb = _execute("results.ipynb", {"LAD_RESULTS_DIR": str(tmp_path / "no_study")}, tmp_path)
    assert "No study results" in _text(nb) and "make reproduce" in _text(nb)


def _synthetic_study(study_dir: Path) -> None:
    """A study folder as the driver writes it, from hand-made evaluation files (no model needed)."""
    from lad_drive.reproduce import plan as P
    from lad_drive.reproduce.aggregate import aggregate, run_metrics
    from lad_drive.reproduce.config import load_study_config

    cfg = load_study_config("quick", ["suites=[tiny]"])
    runs = P.plan_runs(cfg)
    bins = {"bin_edges": [i / 10 for i in range(11)], "count": [0] * 8 + [3, 5],
            "confidence": [float("nan")] * 8 + [0.85, 0.97], "accuracy": [float("nan")] * 8 + [0.66, 0.8]}
    for i, run in enumerate(runs):
        ol = P.openloop_path(study_dir, run)
        ol.parent.mkdir(parents=True, exist_ok=True)
        ol.write_text(json.dumps({"metrics": {"ade": 1.0 + i, "fde": 2.0, "l2_avg": 1.0, "min_ade": 0.5,
                                              "action_accuracy": 0.7, "ece": 0.1, "reliability": bins}}))
        P.multimodal_path(study_dir, run).write_text(json.dumps(
            {"rates": {"instructed": 0.6, "other_mode": 0.1, "averaged": 0.3 - 0.05 * i, "off_mode": 0.05 * i},
             "mode_averaging_rate": 0.3 - 0.05 * i}))
    per_run = {r.name: run_metrics(study_dir, r, ["tiny"]) for r in runs}
    meta = {"study": "quick", "seeds": [1], "suites": ["tiny"], "command": "make reproduce QUICK=1", "commit": "abc",
            "machine": {"platform": "Linux", "cpu_count": "2", "python": "3.11", "torch": "2"}, "finished": "now",
            "wall_minutes": 1.0}
    (study_dir / "summary.json").write_text(json.dumps({"meta": meta, "tables": aggregate(cfg, runs, per_run),
                                                        "per_run": per_run, "failures": [], "figures": {}}))


def test_results_notebook_shows_tables_and_figures_of_a_study(tmp_path):
    _synthetic_study(tmp_path / "study")
    nb = _execute("results.ipynb", {"LAD_RESULTS_DIR": str(tmp_path / "study")}, tmp_path)
    markdown = "\n".join(o["data"].get("text/markdown", "") for c in nb.cells for o in c.get("outputs", [])
                         if "data" in o)
    assert "Table 3" in markdown and "| 1.000 |" in markdown  # one seed: the value without a spread
    images = sum(1 for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
    assert images == 2  # calibration grid + crossroads outcomes (no panels in a synthetic study)
