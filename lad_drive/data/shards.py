"""Clip shards on disk: member encoding, the one tar writer (deterministic and atomic) and the shard manifest.

Members carry fixed metadata (mtime 0, uid 0, mode 0644) so the same samples give byte-identical shards and
the same sha256 on every run; the tar is written under a temporary name and renamed when complete, so a
crash never leaves a half shard under the final name. The writer reports the sha256, size and mtime of the
file as it lies on disk, read back after the fsync, never a figure kept in memory.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import webdataset as wds

from lad_drive.atomic import tmp_name, write_json_atomic
from lad_drive.errors import ConfigError
from lad_drive.fingerprints import digest, sha256_file

MANIFEST_NAME = "manifest.json"
MANIFEST_SCHEMA = "lad-drive-clip-shards/1"


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as the bytes of a C-ordered ``.npy`` file (no pickle): a shard member or a route file."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def file_stamp(path: Path) -> list[int] | None:
    """``[size, mtime_ns]`` of a file (None when absent): the cheap identity a resume check compares.

    A list, not a tuple, so a stamp read back from a JSON record compares equal to a fresh one.
    """
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    return [st.st_size, st.st_mtime_ns]


class ShardWriter:
    """``with ShardWriter(path) as w: w.write(key, {ext: bytes})``; renamed into place on a clean exit, after
    which ``sha256`` and ``stamp`` (``[size, mtime_ns]``) describe the file on disk."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = tmp_name(self.path)
        self.count = 0
        self.sha256: str | None = None
        self.stamp: list[int] | None = None
        self._tar: wds.TarWriter | None = None

    def __enter__(self) -> ShardWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tar = wds.TarWriter(str(self.tmp), user="", group="", mode=0o644, encoder=False, mtime=0)
        return self

    def write(self, key: str, members: dict[str, bytes]) -> None:
        if "." in key or "/" in key:
            raise ValueError(f"sample key {key!r} must not contain dots or slashes (webdataset splits at the dot)")
        self._tar.write({"__key__": key, **members})
        self.count += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        self._tar.close()
        if exc_type is None:
            with open(self.tmp, "rb+") as f:
                os.fsync(f.fileno())
            self.sha256 = sha256_file(self.tmp)
            self.stamp = file_stamp(self.tmp)  # a rename keeps size and mtime
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)


@dataclass
class ShardManifest:
    """``manifest.json`` of a ``lad-data pack`` folder: every shard, the splits, the pack config and the account
    of every source clip (written or skipped with a reason). ``schema`` versions the file; ``load`` refuses others.
    """

    shards: list[dict[str, Any]]  # {"name", "split", "num_samples", "sha256", "size_bytes", "frames"}
    splits: dict[str, dict[str, Any]] = field(default_factory=dict)  # {split: {"shards": [names], "num_samples"}}
    config: dict[str, Any] = field(default_factory=dict)  # the resolved pack config (camera sizes, LiDAR box, ...)
    source_root: str = ""
    fingerprint: str = ""  # of the config and source: a resumed pack must match it
    source_clips: int = 0
    written_clips: int = 0
    skipped_clips: int = 0
    skip_reasons: dict[str, int] = field(default_factory=dict)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    frames_without_actors: int = 0
    warnings: list[str] = field(default_factory=list)
    run: dict[str, Any] = field(default_factory=dict)  # workers, resumed / repacked / removed shards, seconds
    schema: str = MANIFEST_SCHEMA

    @classmethod
    def load(cls, folder: str | Path) -> ShardManifest:
        """The manifest of the shard folder ``folder``; a missing, unreadable or foreign file is a ConfigError."""
        path = Path(folder) / MANIFEST_NAME
        if not path.is_file():
            raise ConfigError(f"{folder} has no {MANIFEST_NAME}: run `lad-data pack` (or set data.shards_dir)")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{path} is not readable JSON ({exc}): run `lad-data pack` again") from None
        schema = data.get("schema") if isinstance(data, dict) else None
        if schema != MANIFEST_SCHEMA:
            raise ConfigError(f"{path} is not a {MANIFEST_SCHEMA} manifest (schema {schema!r}): run `lad-data pack`")
        return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})

    def save(self, folder: str | Path) -> Path:
        path = Path(folder) / MANIFEST_NAME
        write_json_atomic(path, self.to_dict())
        return path

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def shard_names(self, split: str | None = None) -> list[str]:
        return [s["name"] for s in self.shards if split is None or s["split"] == split]

    def content_fingerprint(self) -> str:
        """Fingerprint of the shards' bytes (their names and sha256): what a stage reading this folder depends on."""
        return digest(sorted((s["name"], s["sha256"]) for s in self.shards))

    def sample_counts(self) -> dict[str, int]:
        return {s["name"]: int(s["num_samples"]) for s in self.shards}
