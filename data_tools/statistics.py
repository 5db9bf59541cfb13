"""``lad-data stats``: how the packed clips are distributed (town, weather, instruction family, actions)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from lad_drive.constants import LATERAL_ACTIONS, LONGITUDINAL_ACTIONS
from lad_drive.data.instructions import InstructionError, InstructionTable


def compute_stats(shard_urls, table: InstructionTable | None = None, progress: bool = False) -> dict:
    """Counts per town, weather, split, instruction family/rule (clips) and lateral/longitudinal action (frames)."""
    from tqdm import tqdm

    from lad_drive.data.reader import read_clips

    table = table or InstructionTable.load()
    counts = {name: Counter() for name in ("town", "weather", "split", "family", "rule", "lateral", "longitudinal")}
    clips = frames = notices = 0
    for clip in tqdm(read_clips(shard_urls, decode=False), desc="stats", unit="clip", disable=not progress):
        clips += 1
        frames += len(clip["frame_ids"])
        notices += clip["notice"] is not None
        counts["town"][f"Town{clip['town']:02d}"] += 1
        counts["weather"][str(clip["weather"])] += 1
        counts["split"][clip["split"] or "?"] += 1
        try:
            counts["family"][table.family(clip["instruction_id"])] += 1
            counts["rule"][table.rule(clip["instruction_id"])] += 1
        except InstructionError:
            counts["family"]["unknown"] += 1
        for a in clip["lateral_action"]:
            counts["lateral"][LATERAL_ACTIONS[a] if a >= 0 else "unknown"] += 1
        for a in clip["longitudinal_action"]:
            counts["longitudinal"][LONGITUDINAL_ACTIONS[a] if a >= 0 else "unknown"] += 1
    order = {  # plots and tables read best in the conventions' order, not alphabetically
        "town": lambda k: int(k[4:]), "weather": int,
        "lateral": lambda k: LATERAL_ACTIONS.index(k) if k in LATERAL_ACTIONS else len(LATERAL_ACTIONS),
        "longitudinal": lambda k: LONGITUDINAL_ACTIONS.index(k) if k in LONGITUDINAL_ACTIONS else 99,
    }
    return {"clips": clips, "frames": frames, "clips_with_notice": notices,
            **{k: dict(sorted(v.items(), key=lambda kv, k=k: order.get(k, str)(kv[0]))) for k, v in counts.items()}}


def print_stats(stats: dict, console=None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    console.print(f"[bold]{stats['clips']}[/] clips, [bold]{stats['frames']}[/] frames, "
                  f"{stats['clips_with_notice']} with a notice")
    for name in ("split", "town", "weather", "family", "lateral", "longitudinal"):
        table = Table(title=name, show_header=True)
        table.add_column(name)
        table.add_column("count", justify="right")
        table.add_column("share", justify="right")
        total = max(1, sum(stats[name].values()))
        for k, v in stats[name].items():
            table.add_row(k, str(v), f"{v / total:.1%}")
        console.print(table)


def plot_stats(stats: dict, path: Path) -> None:
    """Six bar charts in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ("split", "town", "weather", "family", "lateral", "longitudinal")
    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    for ax, name in zip(axes.reshape(-1), names):
        items = stats[name]
        ax.bar(range(len(items)), list(items.values()), color="tab:blue")
        ax.set_xticks(range(len(items)), list(items.keys()), rotation=45, ha="right", fontsize=8)
        unit = "frames" if name in ("lateral", "longitudinal") else "clips"
        ax.set_title(f"{name} ({unit})")
    fig.suptitle(f"{stats['clips']} clips, {stats['frames']} frames")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
