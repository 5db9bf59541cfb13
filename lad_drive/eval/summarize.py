"""Merge leaderboard-1.0 results files into the paper's Table 1 (DS/RC/IS per track) and Table 2 (infractions).

Per file (= one run): DS, RC, IS are plain means over its route records, as leaderboard 1.0 computes them.
Infractions come in two forms: ``infractions_lb1`` reproduces leaderboard 1.0 (Σ_routes count /
(score_route · length / 1000), 100x too small because score_route is a percentage) so numbers compare with
published tables; ``infractions_per_km`` is the corrected rate Σ counts / Σ km actually driven, with
km = (RC / 100) · length / 1000. Per track, values are means over runs; the Mean column averages the tracks.
Partial files are reported as such and kept out of the averages unless explicitly included.

The privileged expert's files (``--expert``, a given file whose ``lad_drive.checkpoint`` says so, or the
``eval/expert/<same name>`` file beside a run's ``eval/closed_loop/`` file, as ``make train`` writes them) are never
averaged with the models: they are the ceiling row printed beside them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import (
    INFRACTION_KEYS,
    INFRACTION_SHORT,
    ResultsFile,
    driven_km,
    lb1_route_km,
    read_results,
)
from lad_drive.eval.paired import BootstrapSettings, paired_bootstrap, route_scores

TRACK_ORDER: tuple[str, ...] = ("tiny", "short", "long")
_TRACK_WORD = re.compile(r"(?<![a-z])(tiny|short|long)(?![a-z])")
METRICS: tuple[str, ...] = ("DS", "RC", "IS")
EXPERT_CHECKPOINT = "<privileged expert>"  # what lad_drive.eval.expert writes as lad_drive.checkpoint
EXPERT_ROW = "Expert (privileged)"


@dataclass
class FileSummary:
    name: str
    track: str
    path: Path
    DS: float
    RC: float
    IS: float
    infractions_lb1: dict[str, float]
    infractions_per_km: dict[str, float | None]
    routes: int
    km_driven: float
    problems: list[str] = field(default_factory=list)
    route_scores: dict[str, dict[str, float]] = field(default_factory=dict)  # {route_id: {DS, RC, IS}}

    @property
    def partial(self) -> bool:
        return bool(self.problems)

    def as_json(self) -> dict:
        """The per-file entry of the JSON summary (exactly these keys; run metadata lives in ``runs``)."""
        return {
            "DS": self.DS,
            "RC": self.RC,
            "IS": self.IS,
            "infractions_lb1": dict(self.infractions_lb1),
            "infractions_per_km": dict(self.infractions_per_km),
        }

    def run_info(self) -> dict:
        return {
            "track": self.track,
            "path": str(self.path),
            "routes": self.routes,
            "km_driven": self.km_driven,
            "partial": self.partial,
            "problems": list(self.problems),
        }


def track_from_name(path: str | Path) -> str | None:
    """The track named in a file name: the word tiny/short/long (case-insensitive, not inside another word)."""
    found = set(_TRACK_WORD.findall(Path(path).name.lower()))
    return found.pop() if len(found) == 1 else None


def parse_file_arguments(arguments: Sequence[str]) -> list[tuple[str, Path]]:
    """``TRACK=FILE`` or ``FILE`` (track taken from the file name) → [(track, path)]."""
    pairs = []
    for argument in arguments:
        track, sep, rest = argument.partition("=")
        if sep and track and "/" not in track and not Path(argument).exists():
            pairs.append((track.strip().lower(), Path(rest)))
            continue
        if not Path(argument).exists():
            raise CommandError(f"{argument}: no such results file")
        guessed = track_from_name(argument)
        if guessed is None:
            raise CommandError(
                f"{argument}: cannot tell the track from the file name; pass it as TRACK=FILE (e.g. tiny={argument})"
            )
        pairs.append((guessed, Path(argument)))
    return pairs


def summarize_results(results: ResultsFile, track: str, name: str | None = None) -> FileSummary:
    """One run's DS/RC/IS and infraction rates (both leaderboard-1.0 and corrected per-km forms)."""
    records = results.records
    n = len(records)
    ds = sum(r["scores"]["score_composed"] for r in records) / n
    rc = sum(r["scores"]["score_route"] for r in records) / n
    is_ = sum(r["scores"]["score_penalty"] for r in records) / n
    lb1 = {key: 0.0 for key in INFRACTION_KEYS}
    counts = {key: 0 for key in INFRACTION_KEYS}
    for record in records:
        km = lb1_route_km(record)
        for key in INFRACTION_KEYS:
            count = len(record["infractions"].get(key, []))
            lb1[key] += count / km
            counts[key] += count
    km_driven = sum(driven_km(r) for r in records)
    problems = list(results.problems)
    if km_driven > 0:
        per_km: dict[str, float | None] = {key: counts[key] / km_driven for key in INFRACTION_KEYS}
    else:
        per_km = {key: None for key in INFRACTION_KEYS}
        if any(counts.values()):
            problems.append("no distance driven: per-km infraction rates are undefined")
    return FileSummary(
        name=name or results.path.name,
        track=track,
        path=results.path,
        DS=ds,
        RC=rc,
        IS=is_,
        infractions_lb1=lb1,
        infractions_per_km=per_km,
        routes=n,
        km_driven=km_driven,
        problems=problems,
        route_scores=route_scores(results),
    )


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None and not math.isnan(v)]
    return sum(kept) / len(kept) if kept else None


def _unique_names(pairs: list[tuple[str, Path]]) -> list[str]:
    names = [p.name for _, p in pairs]
    if len(set(names)) == len(names):
        return names
    return [str(p) for _, p in pairs]


def is_expert_file(path: str | Path) -> bool:
    """A results file the privileged expert drove (``lad_drive.checkpoint`` of ``lad_drive.eval.expert``)."""
    import json

    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False  # read_results reports it
    block = document.get("lad_drive") if isinstance(document, dict) else None
    return isinstance(block, dict) and block.get("checkpoint") == EXPERT_CHECKPOINT


def sibling_expert_file(path: str | Path) -> Path | None:
    """``<run>/eval/expert/NAME`` beside ``<run>/eval/closed_loop/NAME`` (the layout ``make train`` writes)."""
    path = Path(path)
    if path.parent.name != "closed_loop":
        return None
    candidate = path.parent.parent / "expert" / path.name
    return candidate if candidate.is_file() and is_expert_file(candidate) else None


def _split_expert(pairs: list[tuple[str, Path]], expert: Sequence[str] | None, find_expert: bool
                  ) -> tuple[list[tuple[str, Path]], list[tuple[str, Path]]]:
    """(model files, expert files): explicit ``expert`` arguments, expert files given as runs, and (with
    ``find_expert``, when no expert file is named) the ``eval/expert/`` files beside the runs."""
    experts = parse_file_arguments(expert or [])
    models = []
    for track, path in pairs:
        (experts if is_expert_file(path) else models).append((track, path))
    if find_expert and not experts:
        for track, path in models:
            found = sibling_expert_file(path)
            if found is not None:
                experts.append((track, found))
    unique, seen = [], set()
    for track, path in experts:
        if (track, path.resolve()) not in seen:
            seen.add((track, path.resolve()))
            unique.append((track, path))
    return models, unique


def _track_table(summaries: list[FileSummary]) -> dict[str, dict]:
    """{TRACK: {DS, RC, IS}} (means over the runs of each track) plus "mean" over the tracks."""
    tracks = [t for t in TRACK_ORDER if any(s.track == t for s in summaries)]
    tracks += sorted({s.track for s in summaries} - set(tracks))
    table = {t: {m: _mean(getattr(s, m) for s in summaries if s.track == t) for m in METRICS} for t in tracks}
    if tracks:
        table["mean"] = {m: _mean(table[t][m] for t in tracks) for m in METRICS}
    return table


def _route_intervals(summaries: list[FileSummary], tracks: list[str]) -> dict[str, dict]:
    """{TRACK: {"routes": n, DS: [lo, hi], RC: [...], IS: [...]}}: the percentile-bootstrap 95 % interval of the
    track's mean over its routes (every run's routes pooled, a route driven twice in one file counted once), so a
    reader sees how far eight routes decide a mean (lad_drive.eval.paired)."""
    out: dict[str, dict] = {}
    for track in tracks:
        scores = [score for s in summaries if s.track == track for score in s.route_scores.values()]
        if not scores:
            continue
        out[track] = {"routes": len(scores)}
        for metric in METRICS:
            low, high = paired_bootstrap(np.array([score[metric] for score in scores]), BootstrapSettings())
            out[track][metric] = [low, high]
    return out


def _expert_summary(pairs: list[tuple[str, Path]], include_partial: bool) -> dict:
    summaries = [summarize_results(read_results(path), track, name)
                 for (track, path), name in zip(pairs, _unique_names(pairs))]
    used = [s for s in summaries if include_partial or not s.partial]
    return {"table": _track_table(used),
            "runs": {s.name: {**s.run_info(), **{m: getattr(s, m) for m in METRICS}} for s in summaries},
            "excluded": [s.name for s in summaries if s not in used]}


def summarize_files(arguments: Sequence[str], include_partial: bool = False, expert: Sequence[str] | None = None,
                    find_expert: bool = True) -> dict:
    """The JSON summary of ``lad-eval summarize``.

    ``{"files": {NAME: {DS, RC, IS, infractions_lb1: {KEY: v}, infractions_per_km: {KEY: v}}},
    "table": {TRACK: {DS, RC, IS}, "mean": {DS, RC, IS}}}`` plus ``runs`` (per file: track, routes, km driven,
    partial, problems), ``runs_per_track``, ``infractions`` (Table 2: {TRACK|"mean": {"lb1", "per_km"}}) and
    ``excluded`` (partial files left out of the averages), ``ci95`` ({TRACK: {"routes": n, DS|RC|IS: [lo, hi]}}: the
    bootstrap 95 % interval of each track's mean over its routes). With an expert file (``expert`` arguments ``[TRACK=]FILE``,
    expert files among ``arguments``, or with ``find_expert`` the ``eval/expert/`` file beside a run) also
    ``expert``: ``{"table": {TRACK: {DS, RC, IS}, "mean"}, "runs": {NAME: {...}}, "excluded": [...]}``, kept out of
    every model average.
    """
    pairs, experts = _split_expert(parse_file_arguments(arguments), expert, find_expert)
    if not pairs:
        raise CommandError("no results files of a model given" if experts else "no results files given")
    summaries = [
        summarize_results(read_results(path), track, name) for (track, path), name in zip(pairs, _unique_names(pairs))
    ]
    files = {s.name: s.as_json() for s in summaries}
    runs_info = {s.name: s.run_info() for s in summaries}
    used = [s for s in summaries if include_partial or not s.partial]
    excluded = [s.name for s in summaries if s not in used]

    table = _track_table(used)
    tracks = [t for t in table if t != "mean"]
    runs_per_track: dict[str, int] = {}
    infractions: dict[str, dict] = {}
    for track in tracks:
        runs = [s for s in used if s.track == track]
        runs_per_track[track] = len(runs)
        infractions[track] = {
            "lb1": {k: _mean(s.infractions_lb1[k] for s in runs) for k in INFRACTION_KEYS},
            "per_km": {k: _mean(s.infractions_per_km[k] for s in runs) for k in INFRACTION_KEYS},
        }
    if tracks:
        infractions["mean"] = {
            form: {k: _mean(infractions[t][form][k] for t in tracks) for k in INFRACTION_KEYS}
            for form in ("lb1", "per_km")
        }
    summary = {
        "files": files,
        "table": table,
        "ci95": _route_intervals(used, tracks),
        "runs": runs_info,
        "runs_per_track": runs_per_track,
        "infractions": infractions,
        "excluded": excluded,
    }
    if experts:
        summary["expert"] = _expert_summary(experts, include_partial)
    return summary


# --- rendering ------------------------------------------------------------------------------------------------


def _fmt(value: float | None, metric: str) -> str:
    if value is None:
        return "n/a"
    return f"{value:.2f}" if metric in ("IS", "rate") else f"{value:.1f}"


def _track_label(track: str) -> str:
    return track.capitalize() if track != "mean" else "Mean"


def _problem_lines(summary: dict) -> list[str]:
    lines = []
    for name, info in summary["runs"].items():
        if info["problems"]:
            state = "excluded" if name in summary["excluded"] else "included"
            lines.append(f"partial: {name} ({state}): " + "; ".join(info["problems"]))
    for name, info in _expert_runs(summary):
        if info["problems"]:
            state = "excluded" if name in summary["expert"]["excluded"] else "included"
            lines.append(f"partial: expert {name} ({state}): " + "; ".join(info["problems"]))
    return lines


def _expert_cells(summary: dict, columns: list[str]) -> list[str] | None:
    """The expert's DS / RC / IS under the model's columns (its Mean over those tracks); None without an expert."""
    expert = summary.get("expert")
    if not expert:
        return None
    table = expert["table"]
    tracks = [t for t in columns if t != "mean"]
    values = {t: table.get(t, {}) for t in tracks}
    values["mean"] = {m: (_mean(values[t].get(m) for t in tracks) if all(values[t] for t in tracks) else None)
                      for m in METRICS}
    return [_fmt(values[t].get(m), m) for t in columns for m in METRICS]


def _expert_runs(summary: dict) -> list[tuple[str, dict]]:
    expert = summary.get("expert") or {}
    return list(expert.get("runs", {}).items())


def to_markdown(summary: dict, method: str = "LAD-Drive") -> str:
    """Table 1 (tracks + Mean, the expert's ceiling row beside the model's), Table 2 (infractions, both forms) and
    the per-run rows, as Markdown."""
    table = summary["table"]
    columns = [t for t in table if t != "mean"] + (["mean"] if "mean" in table else [])
    out = ["## Table 1: driving score (DS), route completion (RC), infraction score (IS)", ""]
    header = "| | " + " | ".join(f"{_track_label(t)} {m}" for t in columns for m in METRICS) + " |"
    out += [header, "|---|" + "---|" * (len(columns) * len(METRICS))]
    cells = [_fmt(table[t][m], m) for t in columns for m in METRICS]
    out += [f"| {method} | " + " | ".join(cells) + " |"]
    expert_cells = _expert_cells(summary, columns)
    if expert_cells is not None:
        out += [f"| {EXPERT_ROW} | " + " | ".join(expert_cells) + " |"]
    out.append("")
    intervals = summary.get("ci95") or {}
    if intervals:
        out += [f"95 % interval of the mean over routes (bootstrap), {method}:", ""]
        out += ["| track | routes | DS | RC | IS |", "|---|---|---|---|---|"]
        for t, row in intervals.items():
            cells = [f"[{_fmt(row[m][0], m)}, {_fmt(row[m][1], m)}]" for m in METRICS]
            out.append(f"| {_track_label(t)} | {row['routes']} | " + " | ".join(cells) + " |")
        out.append("")

    short = [INFRACTION_SHORT[k] for k in INFRACTION_KEYS]
    for form, title in (("lb1", "as leaderboard 1.0 computes them"), ("per_km", "corrected, per km driven")):
        out += [f"## Table 2: infractions ({title})", ""]
        out += ["| track | DS | RC | IS | " + " | ".join(short) + " |", "|---|" + "---|" * (3 + len(short))]
        for t in columns:
            rates = summary["infractions"][t][form]
            row = [_fmt(table[t][m], m) for m in METRICS] + [_fmt(rates[k], "rate") for k in INFRACTION_KEYS]
            out.append(f"| {_track_label(t)} | " + " | ".join(row) + " |")
        out.append("")

    out += ["## Runs", "", "| file | track | routes | DS | RC | IS | km driven | status |", "|---|---|---|---|---|---|---|---|"]
    for name, scores in summary["files"].items():
        info = summary["runs"][name]
        status = ("excluded: partial" if name in summary["excluded"] else "partial") if info["partial"] else "complete"
        out.append(
            f"| {name} | {info['track']} | {info['routes']} | {_fmt(scores['DS'], 'DS')} | "
            f"{_fmt(scores['RC'], 'RC')} | {_fmt(scores['IS'], 'IS')} | {info['km_driven']:.3f} | {status} |"
        )
    for name, info in _expert_runs(summary):
        status = "expert" + ((", excluded: partial" if name in summary["expert"]["excluded"] else ", partial")
                             if info["partial"] else "")
        out.append(
            f"| {name} | {info['track']} | {info['routes']} | {_fmt(info['DS'], 'DS')} | {_fmt(info['RC'], 'RC')} | "
            f"{_fmt(info['IS'], 'IS')} | {info['km_driven']:.3f} | {status} |"
        )
    problems = _problem_lines(summary)
    if problems:
        out += [""] + [f"- {line}" for line in problems]
    return "\n".join(out) + "\n"


def to_latex(summary: dict, method: str = "LAD-Drive") -> str:
    """The same tables as LaTeX tabulars in the paper's layout (booktabs)."""
    table = summary["table"]
    columns = [t for t in table if t != "mean"] + (["mean"] if "mean" in table else [])
    spec = "l " + " ".join("ccc" for _ in columns)
    out = ["% Table 1", f"\\begin{{tabular}}{{{spec}}}", "  \\toprule"]
    out.append("  Method & " + " & ".join(f"\\multicolumn{{3}}{{c}}{{{_track_label(t)}}}" for t in columns) + " \\\\")
    out.append("  & " + " & ".join("DS $\\uparrow$ & RC $\\uparrow$ & IS $\\uparrow$" for _ in columns) + " \\\\")
    out.append("  \\midrule")
    out.append(f"  {method} & " + " & ".join(_fmt(table[t][m], m) for t in columns for m in METRICS) + " \\\\")
    expert_cells = _expert_cells(summary, columns)
    if expert_cells is not None:
        out.append(f"  \\textit{{{EXPERT_ROW}}} & " + " & ".join(expert_cells) + " \\\\")
    out += ["  \\bottomrule", "\\end{tabular}", ""]

    short = [INFRACTION_SHORT[k] for k in INFRACTION_KEYS]
    for form, title in (("lb1", "leaderboard 1.0"), ("per_km", "per km driven")):
        out += [f"% Table 2 ({title})", "\\begin{tabular}{l ccc " + "c" * len(short) + "}", "  \\toprule"]
        out.append("  Track & DS $\\uparrow$ & RC $\\uparrow$ & IS $\\uparrow$ & "
                   + " & ".join(f"{s} $\\downarrow$" for s in short) + " \\\\")
        out.append("  \\midrule")
        for t in columns:
            rates = summary["infractions"][t][form]
            row = [_fmt(table[t][m], m) for m in METRICS] + [_fmt(rates[k], "rate") for k in INFRACTION_KEYS]
            out.append(f"  {_track_label(t)} & " + " & ".join(row) + " \\\\")
        out += ["  \\bottomrule", "\\end{tabular}", ""]
    out += [f"% {line}" for line in _problem_lines(summary)]
    return "\n".join(out) + "\n"
