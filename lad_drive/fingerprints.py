"""Content fingerprints: what decides that a pipeline stage, or a packed shard, is up to date.

A fingerprint is the short sha256 of JSON-able data: a stage's own config plus the fingerprints of what it reads.
It changes exactly when something the stage depends on changes, and never because a file was merely touched or
copied (file times decided this before: a copy, a `git checkout` or a clock skew made outputs look new or old).
A stage leaves its fingerprint in a small stamp file beside its output (:func:`stamp_path`); the next run compares.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from lad_drive.atomic import write_json_atomic

DIGEST_CHARS = 16  # hex characters kept: 64 bits, ample for telling configurations apart


def digest(data: Any) -> str:
    """Short stable hash of JSON-able data (mapping key order does not matter; other objects hash by ``str``)."""
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:DIGEST_CHARS]


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in chunks (shards, checkpoints, downloaded LLM weights)."""
    hasher = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            hasher.update(block)
    return hasher.hexdigest()


def stamp_path(output: Path) -> Path:
    """Where the fingerprint of ``output`` is kept: ``<folder>/.fingerprint.json`` or ``.<file>.fingerprint.json``."""
    output = Path(output)
    if output.is_dir() or not output.suffix:
        return output / ".fingerprint.json"
    return output.with_name(f".{output.name}.fingerprint.json")


def read_stamp(output: Path) -> str | None:
    """The fingerprint recorded for ``output``; None when there is none or it cannot be read."""
    try:
        return str(json.loads(stamp_path(output).read_text())["fingerprint"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_stamp(output: Path, fingerprint: str, inputs: Any = None) -> None:
    """Record ``fingerprint`` for ``output`` (and, for whoever reads the stamp, the ``inputs`` it was made from)."""
    write_json_atomic(stamp_path(output), {"fingerprint": fingerprint, "inputs": inputs}, default=str)


def clear_stamp(output: Path) -> None:
    """Forget the fingerprint of ``output`` before remaking it, so a run that fails half-way is never current."""
    stamp_path(output).unlink(missing_ok=True)


def is_current(outputs: list[Path] | Path, fingerprint: str) -> bool:
    """Every output exists and the first one's stamp records ``fingerprint``."""
    outputs = [Path(outputs)] if isinstance(outputs, (str, Path)) else [Path(p) for p in outputs]
    return bool(outputs) and all(p.exists() for p in outputs) and read_stamp(outputs[0]) == fingerprint
