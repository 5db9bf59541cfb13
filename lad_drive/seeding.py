"""Seeds that are the same on every machine and in every process (``hash()`` of a str is salted per interpreter)."""

from __future__ import annotations

import zlib


def stable_seed(*parts: object, sep: str = "|", mask: int = 0x7FFFFFFF) -> int:
    """crc32 of the parts' ``str`` joined by ``sep``, masked (default: a non-negative 31-bit int)."""
    return zlib.crc32(sep.join(str(p) for p in parts).encode()) & mask
