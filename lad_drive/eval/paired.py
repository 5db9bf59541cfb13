"""Paired comparison of two leaderboard-1.0 results files on the routes both drove (`lad-eval summarize --compare`).

Why paired: route difficulty dominates closed-loop scores (one recipe scores 29-49 DS across seeds on the same 8
routes), so two models are compared route by route — the difference B − A per shared route id — and the
uncertainty is a percentile bootstrap over routes of the mean difference. A difference whose 95 % interval
contains 0 is not decided by these routes.

Routes are matched by ``route_id``; a file that drove a route more than once (evaluation repetitions) contributes
the mean of its records for that route, so each route weighs the same.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import ResultsFile

# Leaderboard-1.0 score of each metric in a route record.
METRIC_SCORES: dict[str, str] = {"DS": "score_composed", "RC": "score_route", "IS": "score_penalty"}


@dataclass(frozen=True)
class BootstrapSettings:
    resamples: int = 10000
    confidence: float = 0.95
    seed: int = 0

    def __post_init__(self):
        if self.resamples < 1:
            raise CommandError(f"--resamples must be >= 1, got {self.resamples}")
        if not 0.0 < self.confidence < 1.0:
            raise CommandError(f"the confidence level must be in (0, 1), got {self.confidence}")


def route_scores(results: ResultsFile) -> dict[str, dict[str, float]]:
    """{route_id: {DS, RC, IS}}: the mean over the file's records of that route."""
    grouped: dict[str, list[dict]] = defaultdict(list)
    for record in results.records:
        grouped[str(record.get("route_id"))].append(record["scores"])
    return {route: {metric: float(np.mean([s[key] for s in scores])) for metric, key in METRIC_SCORES.items()}
            for route, scores in grouped.items()}


def paired_bootstrap(differences: np.ndarray, settings: BootstrapSettings) -> tuple[float, float]:
    """Percentile interval of the mean of ``differences`` (one per route) over route resamples; the same
    interval serves one model's mean score over its routes (`lad-eval summarize`)."""
    differences = np.asarray(differences, dtype=np.float64)
    rng = np.random.default_rng(settings.seed)
    picks = rng.integers(0, len(differences), size=(settings.resamples, len(differences)))
    means = differences[picks].mean(axis=1)
    tail = (1.0 - settings.confidence) / 2.0 * 100.0
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return float(low), float(high)


def compare_results(a: ResultsFile, b: ResultsFile, settings: BootstrapSettings | None = None) -> dict:
    """``{"routes": n, METRIC: {"mean_a", "mean_b", "mean_difference", "ci95": [lo, hi]}}`` for DS, RC and IS,
    difference = B − A over the routes both files drove (sorted by route id, so the order of records is moot)."""
    return compare_route_scores(route_scores(a), route_scores(b), settings, names=(str(a.path), str(b.path)))


def shared_routes(scores_a: dict, scores_b: dict, names: tuple[str, str] = ("A", "B")) -> list[str]:
    """The route ids both score dicts hold, sorted; a one-line CommandError when they share none."""
    shared = sorted(set(scores_a) & set(scores_b))
    if not shared:
        raise CommandError(f"{names[0]} and {names[1]} share no route id: a paired comparison needs the same routes "
                           f"(A drove {len(scores_a)}, B {len(scores_b)})")
    return shared


def compare_route_scores(scores_a: dict[str, dict[str, float]], scores_b: dict[str, dict[str, float]],
                         settings: BootstrapSettings | None = None, names: tuple[str, str] = ("A", "B")) -> dict:
    """:func:`compare_results` on the per-route scores of :func:`route_scores` (for callers that keep them)."""
    settings = settings or BootstrapSettings()
    shared = shared_routes(scores_a, scores_b, names)
    out: dict = {"routes": len(shared)}
    for metric in METRIC_SCORES:
        va = np.array([scores_a[r][metric] for r in shared])
        vb = np.array([scores_b[r][metric] for r in shared])
        low, high = paired_bootstrap(vb - va, settings)
        out[metric] = {"mean_a": float(va.mean()), "mean_b": float(vb.mean()),
                       "mean_difference": float((vb - va).mean()), "ci95": [low, high]}
    return out


def decided(entry: dict) -> bool:
    """Whether the interval excludes 0 (the routes tell the two apart on this metric)."""
    low, high = entry["ci95"]
    return low > 0.0 or high < 0.0


def comparison_markdown(comparison: dict, name_a: str, name_b: str, only_a: int, only_b: int) -> str:
    lines = [f"Paired comparison on {comparison['routes']} shared routes: A = {name_a}, B = {name_b} "
             f"(difference B − A, 95 % bootstrap interval over routes)", "",
             "| metric | A | B | B − A | 95 % CI | |", "|---|---|---|---|---|---|"]
    for metric in METRIC_SCORES:
        e = comparison[metric]
        digits = 3 if metric == "IS" else 1
        verdict = "decided" if decided(e) else "not decided (CI contains 0)"
        lines.append(f"| {metric} | {e['mean_a']:.{digits}f} | {e['mean_b']:.{digits}f} | "
                     f"{e['mean_difference']:+.{digits}f} | [{e['ci95'][0]:+.{digits}f}, {e['ci95'][1]:+.{digits}f}] | "
                     f"{verdict} |")
    if only_a or only_b:
        lines += ["", f"Left out: {only_a} route(s) only in A, {only_b} only in B."]
    return "\n".join(lines) + "\n"
