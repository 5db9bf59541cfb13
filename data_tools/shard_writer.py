"""Deterministic, atomic webdataset tar shards.

Members carry fixed metadata (mtime 0, uid 0, mode 0644) so the same samples give byte-identical shards and
the same sha256 on every run; the tar is written under a temporary name and renamed when complete, so a
crash never leaves a half shard under the final name.
"""

from __future__ import annotations

import hashlib
import io
import os
import tarfile
from pathlib import Path


def tmp_name(final: Path) -> Path:
    return final.with_name(f".{final.name}.tmp")


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


class ShardWriter:
    """``with ShardWriter(path) as w: w.write(key, {ext: bytes})``; renamed into place on a clean exit."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = tmp_name(self.path)
        self.count = 0
        self._tar: tarfile.TarFile | None = None

    def __enter__(self) -> ShardWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tar = tarfile.open(self.tmp, "w", format=tarfile.GNU_FORMAT)
        return self

    def write(self, key: str, members: dict[str, bytes]) -> None:
        if "." in key or "/" in key:
            raise ValueError(f"sample key {key!r} must not contain dots or slashes (webdataset splits at the dot)")
        for ext, data in members.items():
            info = tarfile.TarInfo(f"{key}.{ext}")
            info.size = len(data)
            info.mtime = 0
            info.mode = 0o644
            info.uid = info.gid = 0
            info.uname = info.gname = ""
            self._tar.addfile(info, io.BytesIO(data))
        self.count += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        self._tar.close()
        if exc_type is None:
            with open(self.tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
