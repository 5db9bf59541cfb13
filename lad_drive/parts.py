"""``--part i/n``: one of n disjoint parts of a job (a SLURM array task), shared by `lad-data pack` and
`lad-eval closed-loop` so both read the array's ``$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`` the same way.
Item ``k`` of a job belongs to part ``k % n``: parts stay balanced whatever the item sizes' order."""

from __future__ import annotations

from lad_drive.errors import CommandError


def check_part(part) -> tuple[int, int]:
    """(i, n) as ints, or ValueError unless 0 <= i < n."""
    index, count = (int(v) for v in part)
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"part {index}/{count}: expected 0 <= i < n")
    return index, count


def parse_part(text: str) -> tuple[int, int]:
    """``"i/n"`` (0 <= i < n, as a SLURM array's ``$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT``) -> (i, n)."""
    index, sep, count = str(text).partition("/")
    try:
        if not sep:
            raise ValueError
        return check_part((int(index), int(count)))
    except ValueError:
        raise CommandError(f"--part {text!r}: expected i/n with 0 <= i < n, e.g. --part 0/4") from None


def in_part(k: int, part: tuple[int, int] | None) -> bool:
    """Whether item ``k`` of the job belongs to ``part`` (every item when ``part`` is None)."""
    return part is None or k % part[1] == part[0]
