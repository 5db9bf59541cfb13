"""Which open-loop figure of `make train`'s summary.json predicts the closed loop? Rank correlations over the runs
kept in docs/results/.

Every run folder with a ``summary.json`` and the validation files ``val_tiny_seed1001.json`` /
``val_tiny_seed1002.json`` (16 routes) is one point: its validation DS and RC (means over the routes) against
action accuracy, macro recall, ADE, minADE, counterfactual spread and flip rate. ``--skip`` drops folders whose
planner repeats another folder's (``scan_bev``: §13's planners with another drivable head). Spearman's ρ with a
two-sided permutation p-value. docs/results.md §16 reads it.

    python scripts/openloop_vs_closedloop.py docs/results --skip scan_bev
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FIGURES = {"acc": ("openloop", "action_accuracy"), "macro": ("openloop", "action_macro_recall"),
           "ade": ("openloop", "ade_m"), "minade": ("openloop", "min_ade_m"),
           "spread": (None, "counterfactual_spread_m"), "flip": (None, "instruction_flip_rate")}
VALIDATION = ("val_tiny_seed1001.json", "val_tiny_seed1002.json")


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for value in np.unique(x):  # ties share their mean rank
        ranks[x == value] = ranks[x == value].mean()
    return ranks


def spearman(x: np.ndarray, y: np.ndarray, permutations: int = 10000, seed: int = 0) -> tuple[float, float]:
    """(ρ, two-sided permutation p) of Spearman's rank correlation."""
    rx, ry = _ranks(x), _ranks(y)
    rho = float(np.corrcoef(rx, ry)[0, 1])
    rng = np.random.default_rng(seed)
    null = np.array([np.corrcoef(rx, rng.permutation(ry))[0, 1] for _ in range(permutations)])
    return rho, float((np.abs(null) >= abs(rho) - 1e-12).mean())


def runs(root: Path, skip: list[str]) -> list[dict]:
    rows = []
    for folder in sorted(p.parent for p in root.glob("*/*/summary.json")):
        if any(str(folder.relative_to(root)).startswith(s) for s in skip):
            continue
        if not all((folder / v).is_file() for v in VALIDATION):
            continue
        summary = json.loads((folder / "summary.json").read_text())
        records = [r for v in VALIDATION for r in json.loads((folder / v).read_text())["_checkpoint"]["records"]]
        row = {"run": str(folder.relative_to(root)),
               "DS": float(np.mean([r["scores"]["score_composed"] for r in records])),
               "RC": float(np.mean([r["scores"]["score_route"] for r in records]))}
        for name, (block, key) in FIGURES.items():
            value = (summary.get(block) or {}).get(key) if block else summary.get(key)
            row[name] = float("nan") if value is None else float(value)
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="the results folder (docs/results)")
    parser.add_argument("--skip", nargs="*", default=[], help="folder prefixes to leave out")
    args = parser.parse_args()
    rows = runs(args.root, args.skip)
    if len(rows) < 4:
        raise SystemExit(f"{args.root}: {len(rows)} runs with a summary and both validation files; need >= 4")
    print(f"{len(rows)} runs (validation seeds 1001 + 1002, 16 routes each)\n")
    print("| figure | ρ with DS | p | ρ with RC | p |\n|---|---|---|---|---|")
    for name in FIGURES:
        x = np.array([r[name] for r in rows])
        keep = ~np.isnan(x)
        ds = spearman(x[keep], np.array([r["DS"] for r in rows])[keep])
        rc = spearman(x[keep], np.array([r["RC"] for r in rows])[keep])
        print(f"| {name} | {ds[0]:+.2f} | {ds[1]:.3f} | {rc[0]:+.2f} | {rc[1]:.3f} |")


if __name__ == "__main__":
    main()
