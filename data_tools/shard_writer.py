"""Deterministic, atomic webdataset tar shards.

Members carry fixed metadata (mtime 0, uid 0, mode 0644) so the same samples give byte-identical shards and
the same sha256 on every run; the tar is written under a temporary name and renamed when complete, so a
crash never leaves a half shard under the final name. The writer reports the sha256, size and mtime of the
file as it lies on disk, read back after the fsync, never a figure kept in memory.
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
            self.sha256 = sha256_file(self.tmp)
            self.stamp = file_stamp(self.tmp)  # a rename keeps size and mtime
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
