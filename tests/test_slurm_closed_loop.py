"""scripts/slurm/submit_closed_loop.sh: a closed-loop run as a SLURM array (one route part per task) plus a merge
job; ``DRY_RUN=1`` renders what would be submitted, so the contract is checked without a cluster."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "slurm" / "submit_closed_loop.sh"


def _render(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True,
                          env={**os.environ, "DRY_RUN": "1", "SLURM_PARTITION": "cpu"})


def test_one_array_task_per_part_and_a_merge_of_all_parts():
    done = _render("runs/tiny/last.ckpt", "langauto_short", "2", "4", "results", "controller.steer_scale=0.9")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "#SBATCH --array=0-3" in out and "#SBATCH --partition=cpu" in out
    assert '--part "${SLURM_ARRAY_TASK_ID}/4"' in out
    assert "--suite langauto_short --seed 2" in out and out.count("controller.steer_scale=0.9") == 1
    merge = out.strip().splitlines()[-1]
    assert merge.startswith("# after the array (afterok):") and "merge-parts" in merge
    assert [f"results/parts/langauto_short_seed2/part{i}.json" in merge for i in range(4)] == [True] * 4
    assert merge.endswith("--out results/langauto_short_seed2.json")


@pytest.mark.parametrize("args", [("ckpt", "tiny", "0", "0", "out"), ("ckpt", "tiny", "0")])
def test_bad_arguments_are_refused_with_a_usage_line(args):
    done = _render(*args)
    assert done.returncode == 2 and ("usage" in done.stderr or "NUM_TASKS" in done.stderr)
