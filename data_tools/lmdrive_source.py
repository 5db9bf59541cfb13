"""Read an LMDrive / GraphPilot dataset root: side files, route folders and streamed ``.tar.zst`` route archives.

Archives are read in one streaming pass (zstandard + tarfile ``r|``) that keeps only the members the caller
asks for, so a route is never unpacked to disk and memory holds only the frames being packed.
"""

from __future__ import annotations

import json
import os
import re
import tarfile
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import zstandard

from lad_drive.data.shards import file_stamp
from lad_drive.errors import CommandError

NAVIGATION_LIST = "navigation_instruction_list.txt"
NOTICE_LIST = "notice_instruction_list.json"
DATASET_INDEX = "dataset_index.txt"
ARCHIVE_SUFFIX = ".tar.zst"
# Per-route folders the packer reads; anything else in a route (3d_bbs pickles, birdview, ...) is ignored.
ROUTE_FOLDERS = ("rgb_full", "lidar", "lidar_odd", "measurements_full", "measurements", "scene_graph",
                 "road_bev")  # road_bev: the embedded world's drivable-area grids (optional)
MEASUREMENTS_ALL = "measurements_all.json"
_TOWN = re.compile(r"town(\d+)", re.IGNORECASE)
_WEATHER = re.compile(r"_w(\d+)(?:_|$)")


class SourceError(Exception):
    """A route (or one of its files) cannot be read; ``reason`` is the manifest's skip reason code."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


def route_name(route_path: str) -> str:
    """Route folder name from a ``route_path`` (``sub-0/data/routes_town01_...`` or an archive file name)."""
    name = Path(str(route_path).rstrip("/")).name
    return name[: -len(ARCHIVE_SUFFIX)] if name.endswith(ARCHIVE_SUFFIX) else name


def town_and_weather(name: str) -> tuple[int, int]:
    """Town and weather ids from a route folder name (``routes_town05_long_w12_...``); -1 where absent."""
    town = _TOWN.search(name)
    weather = _WEATHER.search(name)
    return (int(town.group(1)) if town else -1, int(weather.group(1)) if weather else -1)


def _relative_member(name: str, route: str) -> str | None:
    """Archive member path relative to its route folder, or None for anything but ``[<route>/]<folder>/<file>``
    and ``[<route>/]measurements_all.json``: a look-alike member elsewhere in the archive (a backup copy,
    another route, a nested folder) must never stand in for a frame."""
    parts = PurePosixPath(name).parts
    if parts and parts[0] == route:
        parts = parts[1:]
    if parts == (MEASUREMENTS_ALL,) or (len(parts) == 2 and parts[0] in ROUTE_FOLDERS):
        return "/".join(parts)
    return None


class RouteFiles(ABC):
    """Byte access to the files of one route, relative to the route folder (``rgb_full/0012.jpg``)."""

    name: str

    @abstractmethod
    def read(self, relpath: str) -> bytes:
        """The file's bytes; ``SourceError('missing_file')`` when absent."""

    @abstractmethod
    def exists(self, relpath: str) -> bool:
        """Whether the route has this file."""

    def read_optional(self, relpath: str) -> bytes | None:
        return self.read(relpath) if self.exists(relpath) else None


class FolderRoute(RouteFiles):
    """A route folder on disk; files are read lazily."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.name = self.path.name

    def exists(self, relpath: str) -> bool:
        return (self.path / relpath).is_file()

    def read(self, relpath: str) -> bytes:
        try:
            return (self.path / relpath).read_bytes()
        except FileNotFoundError as exc:
            raise SourceError("missing_file", f"{self.name}/{relpath}") from exc
        except OSError as exc:
            raise SourceError("unreadable_file", f"{self.name}/{relpath}: {exc}") from exc


class _ZstdStream:
    """Minimal read-only file over a zstd stream that raises ``EOFError`` if the input ends mid-frame.

    (``tarfile`` in stream mode stops quietly when a truncated archive happens to end between members.)
    """

    def __init__(self, raw, chunk: int = 1 << 20):
        self.raw = raw
        self.chunk = chunk
        self.decoder = zstandard.ZstdDecompressor().decompressobj()
        self.buffer = bytearray()
        self.done = False

    def _fill(self, size: int) -> None:
        while not self.done and (size < 0 or len(self.buffer) < size):
            data = self.raw.read(self.chunk)
            if not data:
                if not self.decoder.eof:
                    raise EOFError("archive ends in the middle of the compressed stream (truncated)")
                self.done = True
                break
            if self.decoder.eof:  # concatenated frames: start a new decoder on the rest
                tail = self.decoder.unused_data
                self.decoder = zstandard.ZstdDecompressor().decompressobj()
                data = tail + data
            self.buffer += self.decoder.decompress(data)

    def read(self, size: int = -1) -> bytes:
        self._fill(size)
        if size < 0:
            size = len(self.buffer)
        out = bytes(self.buffer[:size])
        del self.buffer[:size]
        return out

    def drain(self) -> None:
        while self.read(self.chunk):
            pass


class ArchiveRoute(RouteFiles):
    """A ``.tar.zst`` route archive streamed once; only members accepted by ``wanted`` are kept in memory."""

    def __init__(self, path: Path, wanted: Callable[[str], bool]):
        self.path = Path(path)
        self.name = route_name(self.path.name)
        self.members: dict[str, bytes] = {}
        try:
            with open(self.path, "rb") as raw:
                stream = _ZstdStream(raw)
                with tarfile.open(fileobj=stream, mode="r|") as tar:
                    for member in tar:
                        if not member.isfile():
                            continue
                        rel = _relative_member(member.name, self.name)
                        if rel is None or not wanted(rel):
                            continue
                        handle = tar.extractfile(member)
                        self.members[rel] = handle.read() if handle is not None else b""
                stream.drain()  # a stream cut between two members only shows at the end of the zstd frame
        except (OSError, tarfile.TarError, zstandard.ZstdError, EOFError) as exc:
            raise SourceError("unreadable_archive", f"{self.path.name}: {exc}") from exc

    def exists(self, relpath: str) -> bool:
        return relpath in self.members

    def read(self, relpath: str) -> bytes:
        try:
            return self.members[relpath]
        except KeyError as exc:
            raise SourceError("missing_file", f"{self.name}/{relpath}") from exc


def frame_file(folder: str, frame: int, ext: str) -> str:
    return f"{folder}/{frame:04d}.{ext}"


def wanted_members(frames: Iterable[int], measurements: bool = True) -> Callable[[str], bool]:
    """Member filter for an archive: all measurement files plus the per-frame files of ``frames``."""
    frame_set = {int(f) for f in frames}

    def accept(rel: str) -> bool:
        if rel == MEASUREMENTS_ALL or rel.startswith(("measurements_full/", "measurements/")):
            return measurements
        stem = os.path.splitext(os.path.basename(rel))[0]  # Path(rel).stem without pathlib: called per file
        return stem.isdigit() and int(stem) in frame_set

    return accept


def route_stamps(location: Path, frames: Iterable[int]) -> dict[str, list[int]]:
    """Stamps of the source files that packing ``frames`` of a route reads: for a folder every measurement file
    plus the per-frame files of ``frames`` (relative path -> stamp; a file that appears or goes away changes
    the mapping); an archive is streamed as a whole, so it is one file."""
    location = Path(location)
    if not location.is_dir():
        stamp = file_stamp(location)
        return {location.name: stamp} if stamp is not None else {}
    wanted = wanted_members(frames)
    stamps = {}
    if (stamp := file_stamp(location / MEASUREMENTS_ALL)) is not None:
        stamps[MEASUREMENTS_ALL] = stamp
    for folder in ROUTE_FOLDERS:
        try:
            listing = os.scandir(location / folder)
        except (FileNotFoundError, NotADirectoryError):
            continue
        with listing:
            for entry in listing:
                rel = f"{folder}/{entry.name}"
                if wanted(rel) and entry.is_file() and (stamp := file_stamp(entry.path)) is not None:
                    stamps[rel] = stamp
    return stamps


def escapes_root(route_path: str) -> bool:
    """Whether a navigation ``route_path`` leaves the dataset root: absolute, or ``..`` past the top.

    Judged on the text, not on resolved links, so a route folder symlinked into the root stays allowed.
    """
    path = PurePosixPath(route_path)
    return path.is_absolute() or PurePosixPath(os.path.normpath(path)).parts[:1] == ("..",)


def load_measurements(route: RouteFiles, num_frames_hint: int | None = None) -> list[dict]:
    """All per-frame measurement dicts of a route, in frame order.

    ``measurements_all.json`` is preferred; without it, ``measurements_full/%04d.json`` (or
    ``measurements/%04d.json``) is read frame by frame until the first gap.
    """
    raw = route.read_optional(MEASUREMENTS_ALL)
    if raw is not None:
        try:
            data = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SourceError("corrupt_measurements", f"{route.name}/{MEASUREMENTS_ALL}: {exc}") from exc
        if not isinstance(data, list) or not all(isinstance(m, dict) for m in data):
            raise SourceError("corrupt_measurements", f"{route.name}/{MEASUREMENTS_ALL}: expected a list of objects")
        return data
    for folder in ("measurements_full", "measurements"):
        if not route.exists(frame_file(folder, 0, "json")):
            continue
        out = []
        frame = 0
        while route.exists(frame_file(folder, frame, "json")):
            out.append(read_json(route, frame_file(folder, frame, "json")))
            frame += 1
        return out
    if num_frames_hint == 0:
        return []
    raise SourceError("missing_measurements", f"{route.name}: no {MEASUREMENTS_ALL} and no per-frame measurements")


def read_json(route: RouteFiles, relpath: str) -> dict:
    raw = route.read(relpath)
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SourceError("corrupt_measurements", f"{route.name}/{relpath}: {exc}") from exc
    if not isinstance(data, dict):
        raise SourceError("corrupt_measurements", f"{route.name}/{relpath}: expected a JSON object")
    return data


@dataclass
class NavigationEntry:
    """One line of ``navigation_instruction_list.txt`` = one source clip."""

    line: int
    route: str
    route_path: str
    start_frame: int
    end_frame: int
    instruction_id: int
    rule: str
    args: list
    town: int
    weather: int
    route_frames: int | None
    bad_case: bool


@dataclass
class MalformedEntry:
    line: int
    detail: str


@dataclass
class DatasetRoot:
    """The dataset root: side files plus a lookup from route name to its folder or archive."""

    path: Path
    warnings: list[str] = field(default_factory=list)
    allow_outside_root: bool = False
    _index: dict[str, Path] | None = None

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_dir():
            raise CommandError(f"dataset root {self.path} does not exist or is not a folder")
        if not (self.path / NAVIGATION_LIST).is_file():
            raise CommandError(
                f"{self.path} has no {NAVIGATION_LIST}: copy the LMDrive side files next to the route folders"
            )

    # --- side files ---------------------------------------------------------------------------------------

    def navigation_entries(self) -> tuple[list[NavigationEntry], list[MalformedEntry]]:
        entries, malformed = [], []
        with open(self.path / NAVIGATION_LIST, encoding="utf-8", errors="replace") as f:
            for line_no, line in enumerate(f):
                if not line.strip():
                    continue
                try:
                    entries.append(self._parse_entry(line_no, json.loads(line)))
                except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                    malformed.append(MalformedEntry(line_no, f"{NAVIGATION_LIST}:{line_no + 1}: {exc}"))
        return entries, malformed

    def check_route_paths(self, entries: Iterable[NavigationEntry]) -> None:
        """Refuse a navigation list that sends the packer outside the root, unless ``allow_outside_root``."""
        if self.allow_outside_root:
            return
        for entry in entries:
            if escapes_root(entry.route_path):
                raise CommandError(
                    f"{NAVIGATION_LIST}:{entry.line + 1}: route_path {entry.route_path!r} points outside the dataset "
                    f"root {self.path}; fix the line or pass --allow-outside-root to follow it"
                )

    @staticmethod
    def _parse_entry(line_no: int, data: dict) -> NavigationEntry:
        route_path = str(data["route_path"])
        name = route_name(route_path)
        town, weather = town_and_weather(name)
        route_frames = data.get("route_frames")
        return NavigationEntry(
            line=line_no,
            route=name,
            route_path=route_path,
            start_frame=int(data["start_frame"]),
            end_frame=int(data["end_frame"]),
            instruction_id=int(data["instruction_id"]),
            rule=str(data.get("instruction", "")),
            args=list(data.get("instruction_args") or []),
            town=int(data.get("town_id", town)),
            weather=int(data.get("weather_id", weather)),
            route_frames=int(route_frames) if route_frames is not None else None,
            bad_case=str(data.get("bad_case", "False")).lower() == "true",
        )

    def notices(self) -> dict[str, list[dict]]:
        """Route name -> notice entries (``{}`` with a warning when the side file is missing or broken)."""
        path = self.path / NOTICE_LIST
        if not path.is_file():
            self.warnings.append(f"{NOTICE_LIST} missing: clips carry no notices")
            return {}
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(data, dict):
                raise ValueError("expected a JSON object route_path -> list")
        except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
            self.warnings.append(f"{NOTICE_LIST} unreadable ({exc}): clips carry no notices")
            return {}
        out: dict[str, list[dict]] = {}
        for route_path, items in data.items():
            out.setdefault(route_name(route_path), []).extend(i for i in items or [] if isinstance(i, dict))
        return out

    def dataset_index(self) -> dict[str, int]:
        """Route name -> frame count from ``dataset_index.txt`` (``{}`` with a warning when missing)."""
        path = self.path / DATASET_INDEX
        if not path.is_file():
            self.warnings.append(f"{DATASET_INDEX} missing: route lengths come from the navigation list")
            return {}
        out = {}
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[-1].isdigit():
                out[route_name(parts[0])] = int(parts[-1])
        return out

    # --- routes -------------------------------------------------------------------------------------------

    def locate(self, route_path: str) -> Path | None:
        """Folder or archive of a route: ``root/route_path`` first (only inside the root unless
        ``allow_outside_root``), then a search of the root by name."""
        if self.allow_outside_root or not escapes_root(route_path):
            for candidate in (self.path / route_path, self.path / f"{route_path.rstrip('/')}{ARCHIVE_SUFFIX}"):
                if candidate.exists():
                    return candidate
        return self.route_index().get(route_name(route_path))

    def route_index(self, max_depth: int = 4) -> dict[str, Path]:
        """Every route folder / archive below the root (a folder with measurements or rgb_full is a route)."""
        if self._index is not None:
            return self._index
        index: dict[str, Path] = {}
        archives: dict[str, Path] = {}
        base_depth = len(self.path.parts)
        for dirpath, dirnames, filenames in os.walk(self.path):
            here = Path(dirpath)
            for fn in filenames:
                if fn.endswith(ARCHIVE_SUFFIX):
                    archives.setdefault(route_name(fn), here / fn)
            if MEASUREMENTS_ALL in filenames or "measurements_full" in dirnames or "rgb_full" in dirnames:
                index.setdefault(here.name, here)
                dirnames[:] = []
            elif len(here.parts) - base_depth >= max_depth:
                dirnames[:] = []
            else:
                dirnames.sort()
        for name, path in archives.items():
            index.setdefault(name, path)
        self._index = index
        return index


def open_route(location: Path, frames: Iterable[int], measurements: bool = True) -> RouteFiles:
    """A folder or an archive as :class:`RouteFiles` (archives keep only the given frames' files)."""
    location = Path(location)
    if location.is_dir():
        return FolderRoute(location)
    if location.name.endswith(ARCHIVE_SUFFIX):
        return ArchiveRoute(location, wanted_members(frames, measurements))
    raise SourceError("route_not_found", str(location))
