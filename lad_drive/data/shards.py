"""Clip shards on disk: member encoding and the one tar writer (deterministic and atomic).

Members carry fixed metadata (mtime 0, uid 0, mode 0644) so the same samples give byte-identical shards and
the same sha256 on every run; the tar is written under a temporary name and renamed when complete, so a
crash never leaves a half shard under the final name. The writer reports the sha256, size and mtime of the
file as it lies on disk, read back after the fsync, never a figure kept in memory.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import numpy as np
import webdataset as wds


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as the bytes of a C-ordered ``.npy`` file (no pickle): a shard member or a route file."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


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
