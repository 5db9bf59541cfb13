"""Helpers shared by the ``lad-data`` subcommands: config files with CLI overrides, shard arguments."""

from __future__ import annotations

import glob
from pathlib import Path

from omegaconf import OmegaConf

from lad_drive.config import load_group
from lad_drive.data.shards import MANIFEST_NAME, ShardManifest
from lad_drive.errors import CommandError


def load_group_config(group: str, name_or_path: str | None, overrides: dict | None = None) -> dict:
    """``conf/<group>/<name>.yaml`` (or a YAML path) over the group's default, with the CLI's non-None
    ``overrides`` on top, as a plain dict."""
    return OmegaConf.to_container(load_group(group, name_or_path, overrides), resolve=True)


def resolve_shards(specs: list[str], split: str | None = None) -> list[str]:
    """Shard URLs from CLI arguments: a packed folder (its manifest, optionally one split), files, globs or
    webdataset brace patterns. Raises a one-line error when nothing matches."""
    urls: list[str] = []
    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            if (p / MANIFEST_NAME).is_file():
                names = ShardManifest.load(p).shard_names(split)
            else:
                names = sorted(x.name for x in p.glob("*.tar"))
            urls.extend(str(p / n) for n in names)
        elif "{" in spec:
            urls.append(spec)
        elif any(ch in spec for ch in "*?["):
            urls.extend(sorted(glob.glob(spec)))
        elif p.is_file():
            urls.append(str(p))
        else:
            raise CommandError(f"{spec}: no such shard, folder or pattern")
    if not urls:
        raise CommandError(f"no shards found in {' '.join(specs)}" + (f" for split {split!r}" if split else ""))
    return urls
