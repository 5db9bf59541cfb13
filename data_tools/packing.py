"""``lad-data pack``: LMDrive/GraphPilot routes -> webdataset clip shards + ``manifest.json``.

Planning (clip windows, instruction text, split, shard assignment) happens up front and only depends on the
config and the side files, so the result does not depend on the number of workers. Each shard is one job:
a worker reads the routes of its clips once, builds the samples and writes the shard atomically, then leaves
a small record in ``OUT/.pack/``. A re-run reuses a shard only when its record's fingerprint (config, the
shard's clip specs, and the size and mtime of every source file it read) still matches and the shard on disk
is the one the record describes; anything else is re-packed. One writer at a time holds ``OUT/.pack.lock``.
The manifest accounts for every navigation line: written, or skipped with a reason.

Parts (``part=(i, n)``, ``lad-data pack --part i/n``): every part plans the whole dataset the same way and packs
only the shards whose index in the plan is ``i`` modulo ``n``, into its own folder (its own lock), leaving
``part.json`` instead of a manifest. ``merge_pack_parts`` moves the parts' shards and records into one OUT and
writes the manifest a single-node pack writes (every field but ``run``, which describes the invocation).
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import multiprocessing as mp
import os
import re
import shutil
import time
from collections import Counter
from collections.abc import Iterator, Mapping
from contextlib import ExitStack, contextmanager, nullcontext
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from data_tools.clips import ClipSpec, PlanSkip, plan_clips
from data_tools.labeling import LabelingConfig
from data_tools.lmdrive_source import DatasetRoot, SourceError, load_measurements, open_route, route_stamps
from data_tools.pack_schema import PackConfig
from data_tools.samples import RouteArrays, SampleOptions, SkipClip, build_sample
from lad_drive.atomic import tmp_name, write_json_atomic
from lad_drive.config import load_group, merge_checked, typed
from lad_drive.data.instructions import InstructionTable
from lad_drive.data.sensors import CameraSizes
from lad_drive.data.shards import MANIFEST_NAME, ShardManifest, ShardWriter, file_stamp
from lad_drive.errors import CommandError, ConfigError
from lad_drive.fingerprints import digest
from lad_drive.parts import check_part, in_part

STATE_DIR = ".pack"
PART_FILE = "part.json"  # what a part folder holds instead of manifest.json
PART_SCHEMA = "lad-drive-pack-part/1"
LOCK_FILE = ".pack.lock"  # beside STATE_DIR, not in it: --overwrite deletes STATE_DIR while the lock is held
SPLITS = ("train", "val")
_SHARD_NAME = re.compile(rf"(?:{'|'.join(SPLITS)})-\d{{6}}\.tar")  # what _shard_name writes
LABEL_SOURCES = ("geometric", "gt_command")


# --- config -----------------------------------------------------------------------------------------------


def load_pack_config(name_or_path: str | Path = "default", overrides: Mapping | None = None,
                     labeling: str | Path | Mapping | None = "default") -> dict:
    """``conf/pack/<name>.yaml`` (or a YAML path) over ``default.yaml``, with ``conf/labeling/<labeling>.yaml`` under
    ``labeling``.

    Both are composed by Hydra (:func:`lad_drive.config.load_group`) from the files the pipeline's ``data.pack``
    lists, so `lad-data pack --config embedded` and the pipeline read one config; a YAML path of the user's is
    merged over ``default.yaml``. ``overrides`` (a nested mapping) is merged last. Returns a plain dict (what the
    manifest records).
    """
    label = labeling or "default"
    label_cfg = OmegaConf.create(dict(label)) if isinstance(label, Mapping) else load_group("labeling", label)
    cfg = OmegaConf.merge(load_group("pack", name_or_path), {"labeling": label_cfg})
    if overrides:
        cfg = merge_checked("pack", cfg, OmegaConf.create(_plain(overrides)))
    return OmegaConf.to_container(cfg, resolve=True)


def _plain(cfg) -> dict:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return json.loads(json.dumps(dict(cfg), default=str))


def _resolve_config(config) -> dict:
    if config is None:
        return load_pack_config()
    if isinstance(config, (str, Path)):
        return load_pack_config(config)
    cfg = _plain(config)
    if "labeling" not in cfg:
        return load_pack_config(overrides=cfg)
    return load_pack_config(overrides=cfg, labeling=cfg["labeling"])


def _fingerprint(cfg: dict, src: Path) -> str:
    return digest({"config": cfg, "source": str(src.resolve())})


def _validate(cfg: dict) -> PackConfig:
    """The resolved pack config typed (every key and type checked), with the checks a schema cannot make."""
    pack = typed(PackConfig, cfg, "pack")
    if pack.label_source not in LABEL_SOURCES:
        raise ConfigError(f"label_source={pack.label_source!r}; choose one of {LABEL_SOURCES}")
    try:
        pack.cameras.validate()
    except ValueError as exc:
        raise ConfigError(f"pack config: {exc}") from exc
    if pack.shards.clips_per_shard < 1:
        raise ConfigError("shards.clips_per_shard must be >= 1")
    return pack


# --- planning ---------------------------------------------------------------------------------------------


def _assign_shards(specs: list[ClipSpec], cfg: dict, seed: int) -> list[dict]:
    """Contiguous chunks of the (seeded) route order per split; counts from config or clips_per_shard."""
    shards_cfg = cfg["shards"]
    routes = sorted({s.route for s in specs})
    if shards_cfg.get("shuffle_routes", True):
        order = np.random.default_rng(seed).permutation(len(routes))
        routes = [routes[i] for i in order]
    rank = {r: i for i, r in enumerate(routes)}
    jobs = []
    for split in SPLITS:
        clips = sorted((s for s in specs if s.split == split), key=lambda s: (rank[s.route], s.line))
        fixed = (shards_cfg.get("num_shards") or {}).get(split)
        count = int(fixed) if fixed else math.ceil(len(clips) / int(shards_cfg["clips_per_shard"]))
        for i, chunk in enumerate(np.array_split(np.arange(len(clips)), count) if count else []):
            jobs.append({"name": _shard_name(split, i), "split": split,
                         "clips": [clips[j].to_dict() for j in chunk]})
    return jobs


def _shard_name(split: str, index: int) -> str:
    return f"{split}-{index:06d}.tar"


# --- the per-shard job (runs in worker processes) -------------------------------------------------------

_PROGRESS = None


def _init_worker(counter) -> None:
    global _PROGRESS
    _PROGRESS = counter
    import cv2

    cv2.setNumThreads(1)


def _tick(clips: int = 1) -> None:
    if _PROGRESS is not None:
        with _PROGRESS.get_lock():
            _PROGRESS.value += clips


def _skip_record(clip: ClipSpec, reason: str, detail: str) -> dict:
    return {"key": clip.key, "line": clip.line, "route": clip.route, "reason": reason, "detail": detail}


def _frames_read(route_clips: list[ClipSpec]) -> set[int]:
    """Source frames a route's clips read: each clip frame and the one before it (``lidar_odd``)."""
    frames = set()
    for c in route_clips:
        frames.update(c.frames)
        frames.update(f - 1 for f in c.frames if f > 0)
    return frames


def _shard_inputs(job: dict, frames: dict[str, set[int]]) -> dict:
    """What a shard is made from, hashed: its clip specs (the navigation entries after planning, with notices,
    route lengths and instruction text) and, per route, its location plus the stamps of the files it reads."""
    routes = {}
    for name, route_frames in frames.items():
        location = job["locations"][name]
        routes[name] = digest({"location": location, "files": route_stamps(Path(location), route_frames)})
    return {"clips": digest(job["clips"]), "routes": routes}


def _changes(old: dict | None, inputs: dict, shard_stamp: list[int] | None) -> list[str]:
    """Why an earlier record of this shard no longer holds (empty when there is none)."""
    if old is None:
        return []
    old_inputs = old.get("inputs") or {}
    changed = ["clip plan"] if old_inputs.get("clips") != inputs["clips"] else []
    old_routes = old_inputs.get("routes") or {}
    changed += sorted(r for r, digest in inputs["routes"].items() if old_routes.get(r) != digest)
    if shard_stamp != _record_stamp(old):
        changed.append("shard file")
    return changed


def _record_stamp(record: dict) -> list[int]:
    return [record.get("size_bytes"), record.get("mtime_ns")]


def _pack_shard(job: dict) -> tuple[dict, dict]:
    """Resume or write one shard; returns its record and what happened to it (``action``, ``changed``)."""
    out = Path(job["out"]) / job["name"]
    clips = [ClipSpec.from_dict(c) for c in job["clips"]]
    by_route: dict[str, list[ClipSpec]] = {}
    for clip in clips:
        by_route.setdefault(clip.route, []).append(clip)
    frames = {name: _frames_read(route_clips) for name, route_clips in by_route.items()}
    inputs = _shard_inputs(job, frames)
    fingerprint = digest({"config": job["fingerprint"], "inputs": inputs})
    old = _read_record(Path(job["out"]), job["name"])
    shard_stamp = file_stamp(out)
    if old is not None and old.get("fingerprint") == fingerprint and shard_stamp == _record_stamp(old):
        _tick(len(clips))
        return old, {"name": job["name"], "action": "resumed", "changed": []}
    record = _write_shard(job, out, by_route, frames, fingerprint, inputs)
    changed = _changes(old, inputs, shard_stamp)
    return record, {"name": job["name"], "action": "repacked" if old is not None else "packed", "changed": changed}


def _write_shard(job: dict, out: Path, by_route: dict[str, list[ClipSpec]], frames: dict[str, set[int]],
                 fingerprint: str, inputs: dict) -> dict:
    """Build the samples of one shard, write it atomically and leave its record; returns the record."""
    cfg = job["config"]
    opts = SampleOptions(CameraSizes.from_config(cfg.get("cameras")), int(cfg["jpeg_quality"]),
                         float(cfg["lidar"]["ego_half_extent_m"]), cfg["label_source"])
    labeling = LabelingConfig.from_config(cfg.get("labeling"))
    written, skipped = [], []
    notes: Counter = Counter()
    with ShardWriter(out) as writer:
        for route_name_, route_clips in by_route.items():
            try:
                route = open_route(Path(job["locations"][route_name_]), frames[route_name_])
                measurements = load_measurements(route, route_clips[0].route_frames)
                arrays = RouteArrays(measurements, labeling)
            except SourceError as exc:
                reason, detail = exc.reason, exc.detail
            except Exception as exc:  # noqa: BLE001 - a broken route must be counted, never crash the run
                reason, detail = "unexpected_error", f"{route_name_}: {type(exc).__name__}: {exc}"
            else:
                reason = None
            if reason is not None:
                for c in route_clips:
                    skipped.append(_skip_record(c, reason, detail))
                    _tick()
                continue
            for clip in route_clips:
                try:
                    members, clip_notes = build_sample(clip, route, arrays, opts)
                except SkipClip as exc:
                    skipped.append(_skip_record(clip, exc.reason, exc.detail))
                except Exception as exc:  # noqa: BLE001 - bad data must be counted, never crash the run
                    skipped.append(_skip_record(clip, "unexpected_error", f"{type(exc).__name__}: {exc}"))
                else:
                    writer.write(clip.key, members)
                    written.append(clip.key)
                    notes.update(clip_notes)
                _tick()
            del route
    size, mtime_ns = writer.stamp
    record = {"name": job["name"], "split": job["split"], "num_samples": len(written), "samples": written,
              "skipped": skipped, "sha256": writer.sha256, "size_bytes": size, "mtime_ns": mtime_ns,
              "frames": int(notes["frames"]), "frames_without_actors": int(notes["frames_without_actors"]),
              "lidar_points": int(notes["lidar_points"]), "fingerprint": fingerprint, "inputs": inputs}
    write_json_atomic(Path(job["out"]) / STATE_DIR / f"{job['name']}.json", record)
    return record


def _read_record(out: Path, name: str) -> dict | None:
    """The record an earlier run left for shard ``name`` (None when absent or unreadable)."""
    try:
        return json.loads((out / STATE_DIR / f"{name}.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


# --- orchestration ----------------------------------------------------------------------------------------


class _LocalCounter:
    """Same interface as ``multiprocessing.Value`` for single-process packing."""

    def __init__(self):
        self.value = 0

    def get_lock(self):
        return nullcontext()


def _run_jobs(jobs: list[dict], workers: int, total_clips: int, progress: bool,
              context: str) -> list[tuple[dict, dict]]:
    """``_pack_shard`` over the jobs, in job order: (record, outcome) per shard."""
    from tqdm import tqdm

    bar = tqdm(total=total_clips, unit="clip", desc="pack", disable=not progress, dynamic_ncols=True)
    records = []
    try:
        if workers <= 1 or len(jobs) <= 1:
            import cv2

            threads = cv2.getNumThreads()
            counter = _LocalCounter()
            _init_worker(counter)
            try:
                for job in jobs:
                    records.append(_pack_shard(job))
                    bar.update(counter.value - bar.n)
            finally:
                _init_worker(None)
                cv2.setNumThreads(threads)
        else:
            ctx = mp.get_context(context)
            counter = ctx.Value("q", 0)
            with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(counter,)) as pool:
                pending = pool.map_async(_pack_shard, jobs, chunksize=1)
                while not pending.ready():
                    pending.wait(0.25)
                    bar.update(counter.value - bar.n)
                records = pending.get()
                bar.update(counter.value - bar.n)
    finally:
        bar.close()
    return records


def pack_dataset(src, out, config=None, workers: int = 1, progress: bool = True, overwrite: bool = False,
                 allow_outside_root: bool = False, part: tuple[int, int] | None = None) -> dict:
    """Pack the dataset root ``src`` into shards under ``out``; returns (and writes) the manifest.

    ``config``: None (``conf/pack/default.yaml``), a config name/path, or a mapping merged over the default.
    Re-running with the same config resumes: a shard is kept when neither its clip specs nor the files it was
    made from changed, and re-packed otherwise (``run.repacked_shards`` says why). A different config needs
    ``overwrite=True`` (discard what OUT holds and start over) or a new ``out``. A ``route_path`` outside
    ``src`` is refused unless ``allow_outside_root``. With ``workers > 1`` the calling script needs the usual
    ``if __name__ == "__main__":`` guard (spawned worker processes).

    ``part=(i, n)`` packs only part ``i`` of ``n`` (shards ``k`` of the plan with ``k % n == i``) into ``out``,
    a folder of its own, and returns (and writes as ``out/part.json``) what ``merge_pack_parts`` needs instead
    of a manifest.
    """
    t0 = time.perf_counter()
    if part is not None:
        part = check_part(part)
    src, out = Path(src), Path(out)
    cfg = _resolve_config(config)
    pack = _validate(cfg)
    seed = pack.seed
    root = DatasetRoot(src, allow_outside_root=allow_outside_root)
    fingerprint = _fingerprint(cfg, src)
    entries, malformed = root.navigation_entries()
    root.check_route_paths(entries)
    _make_out(out)
    with _exclusive_writer(out):
        _prepare_out(out, fingerprint if part is None else digest({"pack": fingerprint, "part": list(part)}),
                     overwrite)
        table = InstructionTable.load(cfg.get("instruction_table"))
        notices = root.notices()
        lengths = root.dataset_index()
        specs, plan_skips = plan_clips(entries, notices, lengths, table, pack.clips, seed,
                                       set(pack.split.val_weathers or []), set(pack.split.val_towns or []))
        locations, located = {}, []
        for spec in specs:
            if spec.route not in locations:
                loc = root.locate(spec.route_path)
                locations[spec.route] = str(loc) if loc is not None else None
            if locations[spec.route] is None:
                plan_skips.append(PlanSkip(spec.line, spec.route, "route_not_found", spec.route_path, spec.key))
            else:
                located.append(spec)
        plan = _assign_shards(located, cfg, seed)
        jobs = [job for k, job in enumerate(plan) if in_part(k, part)]
        removed = _remove_stale_shards(out, {job["name"] for job in jobs})
        for job in jobs:
            job.update(config=cfg, out=str(out), locations=locations, fingerprint=fingerprint)
        context = str(cfg.get("multiprocessing_context", "spawn"))
        records, outcomes = {}, []
        for rec, outcome in _run_jobs(jobs, workers, sum(len(j["clips"]) for j in jobs), progress, context):
            records[rec["name"]] = rec
            outcomes.append(outcome)
        _check_on_disk(out, records)
        run = {"workers": workers, "resumed_shards": sum(o["action"] == "resumed" for o in outcomes),
               "repacked_shards": [{"name": o["name"], "changed": o["changed"]} for o in outcomes
                                   if o["action"] == "repacked"],
               "removed_shards": removed, "seconds": round(time.perf_counter() - t0, 2)}
        identity = {"source_clips": len(entries) + len(malformed), "source_root": str(src.resolve()),
                    "fingerprint": fingerprint, "config": cfg, "warnings": list(root.warnings)}
        plan_skipped = _plan_skipped(malformed, plan_skips)
        if part is not None:
            document = {"schema": PART_SCHEMA, "part": list(part), "plan": [[j["name"], j["split"]] for j in plan],
                        "plan_skipped": plan_skipped, "identity": identity, "run": run}
            write_json_atomic(out / PART_FILE, document)
            return document
        manifest = _manifest(jobs, records, plan_skipped, **identity, run=run)
        manifest.save(out)
    return manifest.to_dict()


def _read_part(folder: Path) -> dict:
    path = folder / PART_FILE
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise CommandError(f"{folder} holds no {PART_FILE}: pack it with `lad-data pack SRC {folder} --part i/n` "
                           "(or it was merged already)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise CommandError(f"{path} is not readable JSON ({exc}); pack that part again") from None
    if not isinstance(document, dict) or document.get("schema") != PART_SCHEMA:
        raise CommandError(f"{path} is not a {PART_SCHEMA} file; pack that part again")
    return document


def _check_parts(parts: list[tuple[Path, dict]]) -> int:
    """All parts come from one plan and together are each part of it exactly once; returns n."""
    first_dir, first = parts[0]
    count = int(first["part"][1])
    seen: dict[int, Path] = {}
    for folder, doc in parts:
        if doc["identity"]["fingerprint"] != first["identity"]["fingerprint"] or doc["plan"] != first["plan"]:
            raise CommandError(f"{folder} and {first_dir} were packed with different configs or sources; "
                               "pack every part with the same SRC and config")
        index, n = (int(v) for v in doc["part"])
        if n != count:
            raise CommandError(f"{folder} is part {index}/{n} but {first_dir} is one of {count} parts")
        if index in seen:
            raise CommandError(f"{folder} and {seen[index]} are both part {index}/{count}")
        seen[index] = folder
    missing = sorted(set(range(count)) - set(seen))
    if missing:
        raise CommandError(f"parts {', '.join(f'{i}/{count}' for i in missing)} are missing; pack them "
                           "(`lad-data pack SRC DIR --part i/n`) and pass their folders")
    return count


def _move(src: Path, dst: Path, copy: bool) -> None:
    """Move (or copy) one file keeping its mtime, which its record's stamp names; across file systems, copy."""
    if not copy:
        try:
            os.replace(src, dst)
            return
        except OSError as exc:
            if exc.errno != errno.EXDEV:
                raise
    tmp = tmp_name(dst)
    shutil.copy2(src, tmp)
    os.replace(tmp, dst)
    if not copy:
        src.unlink()


def merge_pack_parts(out, part_dirs, overwrite: bool = False, copy: bool = False) -> dict:
    """Merge the folders of ``lad-data pack --part i/n`` (all n parts) into ``out``; returns the manifest.

    Shards and their records are moved (``copy=True``: copied) into ``out`` unchanged, and the manifest is built
    from the same plan and records as a single-node pack, so shards and manifest equal that pack's (all but
    ``run``). Each part's lock is held while it is read, so a part still being packed is refused; a later plain
    ``lad-data pack SRC OUT`` resumes from the merged folder. Moved-from part folders are emptied of what
    ``pack`` wrote there.
    """
    t0 = time.perf_counter()
    out = Path(out)
    folders = [Path(p) for p in part_dirs]
    if not folders:
        raise CommandError("no part folders given")
    if any(f.resolve() == out.resolve() for f in folders):
        raise CommandError(f"OUT {out} is one of the part folders; merge into a folder of its own")
    with ExitStack() as locks:
        for folder in folders:
            if not folder.is_dir():
                raise CommandError(f"{folder}: no such part folder")
            locks.enter_context(_exclusive_writer(folder))
        parts = sorted(((f, _read_part(f)) for f in folders), key=lambda fp: int(fp[1]["part"][0]))
        count = _check_parts(parts)
        records: dict[str, dict] = {}
        source: dict[str, Path] = {}
        for folder, doc in parts:
            index = int(doc["part"][0])
            for k, (name, _) in enumerate(doc["plan"]):
                if k % count != index:
                    continue
                record = _read_record(folder, name)
                if record is None or file_stamp(folder / name) != _record_stamp(record):
                    raise CommandError(f"{folder}: shard {name} of part {index}/{count} is missing or changed; "
                                       f"run its `lad-data pack ... --part {index}/{count}` again")
                records[name], source[name] = record, folder
        first = parts[0][1]
        identity = first["identity"]
        _make_out(out)
        with _exclusive_writer(out):
            _prepare_out(out, identity["fingerprint"], overwrite)
            jobs = [{"name": name, "split": split} for name, split in first["plan"]]
            removed = _remove_stale_shards(out, set(records))
            for name, folder in source.items():
                _move(folder / name, out / name, copy)
                _move(folder / STATE_DIR / f"{name}.json", out / STATE_DIR / f"{name}.json", copy)
            _check_on_disk(out, records)
            runs = [doc["run"] for _, doc in parts]
            run = {"parts": count, "workers": [r["workers"] for r in runs],
                   "resumed_shards": sum(r["resumed_shards"] for r in runs),
                   "repacked_shards": [s for r in runs for s in r["repacked_shards"]], "removed_shards": removed,
                   "part_seconds": [r["seconds"] for r in runs], "seconds": round(time.perf_counter() - t0, 2)}
            manifest = _manifest(jobs, records, first["plan_skipped"], **identity, run=run)
            manifest.save(out)
        if not copy:
            for folder, _ in parts:
                (folder / PART_FILE).unlink(missing_ok=True)
                shutil.rmtree(folder / STATE_DIR, ignore_errors=True)
    return manifest.to_dict()


def _make_out(out: Path) -> None:
    """Create OUT, or say in one line why it cannot be a folder."""
    if out.exists() and not out.is_dir():
        raise CommandError(f"OUT {out} is a file, not a folder; pass a folder path as OUT")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"cannot create the OUT folder {out} ({exc.strerror}); pass another OUT") from exc


@contextmanager
def _exclusive_writer(out: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``OUT/.pack.lock`` while packing: a second writer would delete the first's
    temporary shards and mix two runs' records. The kernel drops the lock when the process ends, so a crashed
    run never leaves OUT locked; the file itself stays (unlinking a lock file races with the next taker)."""
    path = out / LOCK_FILE
    try:
        handle = open(path, "a+")  # closed by the with below; opened apart so an OSError is one line
    except OSError as exc:
        raise CommandError(f"cannot write {path} ({exc.strerror}); pass a writable OUT") from exc
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            raise CommandError(
                f"OUT {out} is being written by another `lad-data pack` (pid {holder}, lock {path}); "
                "wait for it to finish or pass another OUT"
            ) from None
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        yield


def _prepare_out(out: Path, fingerprint: str, overwrite: bool) -> None:
    """Refuse shards of another config/source unless ``overwrite`` (which always starts over); clear leftovers."""
    plan = out / STATE_DIR / "plan.json"
    if overwrite:
        for p in list(out.glob("*.tar")) + [out / MANIFEST_NAME, out / PART_FILE]:
            p.unlink(missing_ok=True)
        shutil.rmtree(out / STATE_DIR, ignore_errors=True)
    elif plan.is_file() and json.loads(plan.read_text()).get("fingerprint") != fingerprint:
        raise CommandError(
            f"{out} holds shards packed with a different config or source; pass --overwrite or a new OUT"
        )
    for stale in out.glob(".*.tmp"):  # only a crashed run leaves these: we hold the lock
        stale.unlink()
    write_json_atomic(plan, {"fingerprint": fingerprint})


def _remove_stale_shards(out: Path, planned: set[str]) -> list[str]:
    """Delete the shards and records an earlier plan wrote that this plan no longer has, so neither ``verify``
    nor a reader globbing ``*.tar`` meets them; returns the names of the deleted shards."""
    names = {p.name for p in out.glob("*.tar")} | {p.stem for p in (out / STATE_DIR).glob("*.tar.json")}
    removed = []
    for name in sorted(n for n in names if n not in planned and _SHARD_NAME.fullmatch(n)):
        (out / STATE_DIR / f"{name}.json").unlink(missing_ok=True)
        if (out / name).is_file():
            (out / name).unlink()
            removed.append(name)
    return removed


def _check_on_disk(out: Path, records: dict[str, dict]) -> None:
    """The manifest describes the shards as they lie on disk: refuse to write it if one changed meanwhile."""
    for name, record in records.items():
        if file_stamp(out / name) != _record_stamp(record):
            raise CommandError(f"{out / name} changed on disk while packing; run `lad-data pack` again")


def _plan_skipped(malformed, plan_skips) -> list[dict]:
    """The skip records planning made (malformed navigation lines, clips planning could not place)."""
    skipped = [{"key": "", "line": m.line, "route": "", "reason": "malformed_navigation_entry", "detail": m.detail}
               for m in malformed]
    skipped += [{"key": s.key, "line": s.line, "route": s.route, "reason": s.reason, "detail": s.detail}
                for s in plan_skips]
    return skipped


def _manifest(jobs, records, plan_skipped: list[dict], source_clips: int, **identity) -> ShardManifest:
    """Shards, splits and the account of every source clip; ``identity``: source root, fingerprint, config,
    warnings, run."""
    skipped = list(plan_skipped)
    shards = []
    for job in jobs:
        rec = records[job["name"]]
        skipped += rec["skipped"]
        shards.append({k: rec[k] for k in ("name", "split", "num_samples", "sha256", "size_bytes", "frames")})
    skipped.sort(key=lambda s: (s["line"], s["key"]))
    written = sum(s["num_samples"] for s in shards)
    if written + len(skipped) != source_clips:
        raise RuntimeError(f"accounting mismatch: {written} written + {len(skipped)} skipped != {source_clips}")
    splits = {}
    for split in SPLITS:
        names = [s["name"] for s in shards if s["split"] == split]
        splits[split] = {"shards": names, "num_samples": sum(s["num_samples"] for s in shards if s["split"] == split)}
    return ShardManifest(
        shards=shards, splits=splits, source_clips=source_clips, written_clips=written, skipped_clips=len(skipped),
        skip_reasons=dict(sorted(Counter(s["reason"] for s in skipped).items())), skipped=skipped,
        frames_without_actors=sum(records[j["name"]].get("frames_without_actors", 0) for j in jobs), **identity)
