"""Files that are whole or absent: written under a temporary name beside the target, then renamed into place.

A crash, a full disk or a reader in another process never sees half a file; the hidden ``.NAME.*.tmp`` leftovers
of a crash are what `lad-data pack` cleans up when it resumes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def tmp_name(final: Path) -> Path:
    return final.with_name(f".{final.name}.tmp")


def write_text_atomic(path: Path, text: str) -> Path:
    """``text`` at ``path``. The temporary name carries the process id, so two processes writing one file never
    write into each other's; the rename gives ``path`` a new inode, so a hard link at ``path`` (an aggregate root
    that links its base's files) is replaced, never written through."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def write_json_atomic(path: Path, data: Any, *, indent: int = 1, sort_keys: bool = True, default=None) -> Path:
    """``data`` as JSON at ``path`` (sorted and indented by default), written as :func:`write_text_atomic`."""
    return write_text_atomic(path, json.dumps(data, indent=indent, sort_keys=sort_keys, default=default))
