"""Render a dataset shard: frames -> backend -> EXR, post-processed image, masks, per-frame record; resumable.

A frame is *done* when its record (``render/records/<name>.json``) exists and the files it lists exist with the
sizes it lists (their SHA-256 is recorded too, for ``merge --checksums``). Every file is written through a
temporary name and an atomic rename, and the record is written last, so a killed process never leaves a
half-written frame: re-running the same command skips the done frames and completes the rest. Each shard keeps
a manifest (``render/manifests/shard-<a>-<b>.json``: resolved config, hashes, versions, seeds, frame range,
per-frame status and checksums). :func:`merge` builds the final label files from the records of every frame that
has its image.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import Config, ConfigError, label_hash, parse_config
from .dataset import PROVENANCE_FILE, DatasetPlan, check_output_dir, git_revision, provenance
from .labels import DatasetLayout, atomic_write_bytes, atomic_write_text, frame_spec, write_labels
from .rng import frame_generator
from .scenes import load_scene

__all__ = [
    "MergeReport",
    "ShardReport",
    "ShardRenderer",
    "format_ranges",
    "load_dataset_config",
    "merge",
    "parse_shard",
    "rerun_postprocess",
]

log = logging.getLogger(__name__)


def parse_shard(text: str, frames: int) -> range:
    """``i/n`` (0-based shard i of n contiguous, near-equal blocks) -> frame range. Raises ValueError."""
    try:
        i_s, n_s = text.split("/")
        i, n = int(i_s), int(n_s)
    except ValueError:
        raise ValueError(f"--shard: got {text!r}; expected i/n with integers, e.g. 3/64") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard: got {text!r}; expected 0 <= i < n")
    return range(i * frames // n, (i + 1) * frames // n)


def format_ranges(indices: Iterable[int]) -> str:
    """Compact text of sorted frame indices: ``0-4,7,9-12``."""
    idx = sorted(set(indices))
    out = []
    start = prev = None
    for k in idx:
        if start is None:
            start = prev = k
        elif k == prev + 1:
            prev = k
        else:
            out.append(f"{start}-{prev}" if prev != start else f"{start}")
            start = prev = k
    if start is not None:
        out.append(f"{start}-{prev}" if prev != start else f"{start}")
    return ",".join(out)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def resident_mib(trim: bool = False) -> float:
    """Resident set size of this process, MiB (Linux ``/proc/self/statm``; NaN elsewhere).

    ``trim``: first return freed heap to the OS (glibc ``malloc_trim``), which removes allocator noise from memory
    growth measurements; it costs a heap walk, so the per-frame log does not use it.
    """
    if trim:
        import ctypes

        try:
            ctypes.CDLL("libc.so.6").malloc_trim(0)
        except OSError:
            pass
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


def load_dataset_config(root: str | Path) -> Config:
    """The resolved config a dataset was made from (``<root>/cpdgen.json``)."""
    prov_path = Path(root) / PROVENANCE_FILE
    try:
        prov = json.loads(prov_path.read_text())
    except FileNotFoundError:
        raise ConfigError([(str(prov_path), "", "not a cpdgen dataset (no provenance file)")]) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError([(str(prov_path), "", f"cannot read: {exc}")]) from None
    return parse_config(prov["config"], str(prov_path))


def record_is_done(layout: DatasetLayout, record_path: Path, checksums: bool = False) -> dict[str, Any] | None:
    """The frame record if the frame is complete, else None.

    Complete: the record parses and every file it lists exists with the recorded size (``checksums=True``: and the
    recorded SHA-256, which reads every byte: slow for the EXRs of a large dataset).
    """
    try:
        rec = json.loads(record_path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    sizes = rec.get("sizes", {})
    for rel, digest in rec.get("files", {}).items():
        p = layout.root / rel
        try:
            size = p.stat().st_size
        except FileNotFoundError:
            return None
        if rel in sizes and size != sizes[rel]:
            return None
        if checksums and _sha256(p) != digest:
            return None
    return rec


# --------------------------------------------------------------------------------------------- shard render
@dataclass
class ShardReport:
    """Outcome of a shard run."""

    frames: range
    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    wall_seconds: float = 0.0
    render_seconds: float = 0.0
    rss_mib: list[float] = field(default_factory=list)


class ShardRenderer:
    """Render frames of a dataset with a backend and write everything a frame needs, resumably.

    Args:
        cfg: resolved config.
        out: dataset folder.
        frames: frames to render (a shard or a range).
        backend: backend name (default ``cfg.render.backend``).
        progress: show a progress bar (frames/s, ETA) on stderr.
        backend_factory: for tests: ``(name, cfg, asset, scene) -> Backend``.
    """

    def __init__(
        self,
        cfg: Config,
        out: str | Path,
        frames: range,
        backend: str | None = None,
        progress: bool = True,
        backend_factory: Callable[..., Any] | None = None,
        force: bool = False,
    ):
        self.cfg = cfg
        self.plan = DatasetPlan.from_config(cfg)
        self.layout = DatasetLayout.from_config(out, cfg)
        self.frames = frames
        self.backend_name = backend or cfg.render.backend
        self.progress = progress
        self._factory = backend_factory
        self.scene = load_scene(cfg.scene.name)
        self.force = force
        self.manifest_path = self.layout.work_dir / "manifests" / f"shard-{frames.start:06d}-{frames.stop:06d}.json"

    # -------------------------------------------------------------------------------------------
    def _prepare_dir(self) -> None:
        root = self.layout.root
        check_output_dir(root, self.cfg, self.force)
        prov_path = root / PROVENANCE_FILE
        if not prov_path.is_file() or self.force:
            root.mkdir(parents=True, exist_ok=True)
            atomic_write_text(prov_path, json.dumps(provenance(self.cfg, "render"), indent=2) + "\n")
        for d in (self.layout.work_dir / "records", self.layout.work_dir / "manifests"):
            d.mkdir(parents=True, exist_ok=True)
        # temporary files of a killed run are invisible (dot-names) and removed here
        for tmp in root.rglob(".*.tmp"):
            try:
                tmp.unlink()
            except OSError:
                pass

    def _backend(self) -> Any:
        if self._factory is not None:
            return self._factory(self.backend_name, self.cfg, self.plan.asset, self.scene)
        from .backends import create_backend

        return create_backend(self.backend_name, self.cfg.render, self.plan.asset, self.scene)

    def _load_manifest(self) -> dict[str, Any]:
        try:
            man = json.loads(self.manifest_path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            man = {}
        if man and man.get("label_hash") != label_hash(self.cfg):
            raise ConfigError(
                [(str(self.manifest_path), "", "shard manifest was made from another config; use another --out")]
            )
        man.update(
            {
                "cpdgen_version": __version__,
                "git_revision": git_revision(),
                "label_hash": label_hash(self.cfg),
                "config": self.cfg.to_dict(),
                "frame_range": [self.frames.start, self.frames.stop],
                "dataset_seed": self.cfg.dataset.seed,
                "backend": self.backend_name,
            }
        )
        man.setdefault("created", _now())
        man.setdefault("frames", {})
        return man

    def _write_manifest(self, man: dict[str, Any]) -> None:
        man["updated"] = _now()
        atomic_write_text(self.manifest_path, json.dumps(man, indent=1) + "\n")

    # -------------------------------------------------------------------------------------------
    def run(self) -> ShardReport:
        """Render the frames not yet done; returns what happened."""
        self._prepare_dir()
        man = self._load_manifest()
        report = ShardReport(self.frames)
        todo = []
        for k in self.frames:
            rec_path = self.layout.record_path(_name(k, self.cfg))
            rec = record_is_done(self.layout, rec_path)
            if rec is not None:
                report.skipped.append(k)
                man["frames"].setdefault(str(k), {"status": "done", "files": rec["files"]})
            else:
                todo.append(k)
        self._write_manifest(man)
        if not todo:
            log.info("all %d frames of %s are done", len(self.frames), self.manifest_path.name)
            return report
        records = {r["frame_index"]: r for r in self.plan.records(np.asarray(todo))}
        t_start = time.perf_counter()
        backend = self._backend()
        man["backend_info"] = {"device": getattr(backend, "device", None)}
        try:
            meshes = _meshes(self.plan.asset)
            bar = _progress(len(todo), self.progress, f"render {self.frames.start}:{self.frames.stop}")
            for k in todo:
                try:
                    entry, rs = self._render_one(backend, records[k], meshes)
                    report.rendered.append(k)
                    report.render_seconds += rs
                    man["frames"][str(k)] = entry
                    man["backend_info"].update(entry.get("backend_info", {}))
                except Exception as exc:  # keep going: the frame is marked failed and retried next run
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    log.exception("frame %d failed", k)
                    report.failed[k] = f"{type(exc).__name__}: {exc}"
                    man["frames"][str(k)] = {"status": "failed", "error": report.failed[k]}
                self._write_manifest(man)
                report.rss_mib.append(resident_mib())
                bar.update(1)
                _maybe_inject_kill(len(report.rendered))
            bar.close()
        finally:
            close = getattr(backend, "close", None)
            if close is not None:
                close()
        report.wall_seconds = time.perf_counter() - t_start
        return report

    def _render_one(self, backend: Any, rec: dict[str, Any], meshes: Any) -> tuple[dict[str, Any], float]:
        from .exr import write_render_exr
        from .pixel_labels import pixel_labels
        from .postprocess import encode_image, encode_mask_png, postprocess, postprocess_params

        cfg, layout = self.cfg, self.layout
        spec = frame_spec(rec, cfg, self.plan.camera, self.scene.earth)
        t0 = time.perf_counter()
        result = backend.render(spec)
        t_render = time.perf_counter() - t0
        name, split = rec["filename"], rec["split"]
        files: dict[str, str] = {}

        sizes: dict[str, int] = {}

        def put(path: Path, data: bytes) -> None:
            atomic_write_bytes(path, data)
            rel = str(path.relative_to(layout.root))
            files[rel], sizes[rel] = hashlib.sha256(data).hexdigest(), len(data)

        if cfg.output.keep_exr:
            exr = layout.exr_path(name)
            exr.parent.mkdir(parents=True, exist_ok=True)
            tmp = exr.with_name(f".{exr.name}.tmp")
            write_render_exr(tmp, result)
            os.replace(tmp, exr)
            rel = str(exr.relative_to(layout.root))
            files[rel], sizes[rel] = _sha256(exr), exr.stat().st_size
        img = postprocess(result.color, cfg.postprocess, frame_generator(cfg.dataset.seed, spec.index, "postprocess"))
        put(layout.image_path(split, name), encode_image(img, cfg.output.image_format, cfg.postprocess.jpeg_quality))
        if cfg.output.write_masks:
            put(layout.mask_path(split, name), encode_mask_png(result.target_mask()))
            put(layout.part_mask_path(split, name), encode_mask_png(result.part_index))
        pix = pixel_labels(result, rec, self.plan.camera, self.plan.asset, meshes)
        render_info = {
            "backend": result.backend,
            "render_seconds": float(result.render_seconds),
            "wall_seconds": float(t_render),
            "samples": cfg.render.samples,
            "quality": cfg.render.quality,
            **{k: v for k, v in result.info.items() if _jsonable(v)},
        }
        full = {
            **rec,
            "pixels": pix,
            "render": render_info,
            "postprocess": postprocess_params(cfg.postprocess),
            "files": files,
            "sizes": sizes,
        }
        atomic_write_text(layout.record_path(name), json.dumps(full, separators=(",", ":"), allow_nan=False) + "\n")
        entry = {
            "status": "done",
            "files": files,
            "sizes": sizes,
            "render_seconds": float(result.render_seconds),
            "backend_info": {k: v for k, v in result.info.items() if k in ("device", "bpy_version", "variant")},
        }
        entry["frame_wall_seconds"] = time.perf_counter() - t0  # render + EXR + post-processing + labels + writes
        return entry, float(result.render_seconds)


def _maybe_inject_kill(rendered: int) -> None:
    """Fault injection for the kill-and-resume tests: ``CPDGEN_FAULT_KILL_AFTER=N`` and ``CPDGEN_FAULT_MARKER=path``
    make the first process that has rendered N frames create the marker and SIGKILL itself (no clean-up runs)."""
    n = os.environ.get("CPDGEN_FAULT_KILL_AFTER")
    marker = os.environ.get("CPDGEN_FAULT_MARKER")
    if not n or not marker or rendered < int(n):
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.close(fd)
    import signal

    os.kill(os.getpid(), signal.SIGKILL)


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v, allow_nan=False)
        return True
    except (TypeError, ValueError):
        return False


def _name(k: int, cfg: Config) -> str:
    from .labels import image_filename

    return image_filename(k, cfg.output.image_format)


def _meshes(asset: Any) -> Any:
    try:
        from .mesh import load_part_meshes

        return load_part_meshes(asset)
    except ImportError:  # trimesh missing: pixel labels fall back to what needs no mesh
        return None


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)


# --------------------------------------------------------------------------------------------- merge
@dataclass
class MergeReport:
    """What :func:`merge` found and wrote."""

    done: list[int]
    missing: list[int]
    failed: dict[int, str]
    shards: int
    layout: DatasetLayout


def merge(root: str | Path, checksums: bool = False) -> MergeReport:
    """Build the final SPEED+/SPEED label files from the frame records of every shard.

    Labels are written only for frames that have their image (a complete record); the missing frames are
    reported. Shard manifests made from a config with different labels are refused (ConfigError naming them).
    Frames count as complete when their files have the recorded sizes; ``checksums=True`` also re-hashes them.
    """
    root = Path(root)
    cfg = load_dataset_config(root)
    layout = DatasetLayout.from_config(root, cfg)
    want = label_hash(cfg)
    failed: dict[int, str] = {}
    manifests = sorted((layout.work_dir / "manifests").glob("shard-*.json"))
    bad = []
    for mp in manifests:
        man = json.loads(mp.read_text())
        if man.get("label_hash") != want:
            bad.append(
                (
                    str(mp),
                    "",
                    f"shard made from another config (label hash {man.get('label_hash')}, the "
                    f"dataset's is {want}); move it away or re-render it",
                )
            )
        for k, e in man.get("frames", {}).items():
            if e.get("status") == "failed":
                failed[int(k)] = e.get("error", "")
    if bad:
        raise ConfigError(bad)
    plan = DatasetPlan.from_config(cfg)
    records = []
    for k in range(cfg.dataset.frames):
        rec = record_is_done(layout, layout.record_path(_name(k, cfg)), checksums)
        if rec is not None:
            records.append(rec)
    done = [r["frame_index"] for r in records]
    done_set = set(done)
    missing = [k for k in range(cfg.dataset.frames) if k not in done_set]
    for r in records:  # records keep their files/render info; the metadata lines keep everything but 'files'
        r.pop("files", None)
        r.pop("sizes", None)
    write_labels(root, cfg, plan.camera, plan.asset, records, plan.split_names)
    summary = {
        "merged": _now(),
        "frames_done": len(done),
        "frames_missing": format_ranges(missing),
        "shards": len(manifests),
    }
    atomic_write_text(layout.work_dir / "merge.json", json.dumps(summary, indent=2) + "\n")
    failed = {k: v for k, v in failed.items() if k not in done_set}
    return MergeReport(done, missing, failed, len(manifests), layout)


# --------------------------------------------------------------------------------------------- postprocess
def rerun_postprocess(
    root: str | Path, overrides: Iterable[str], frames: range | None = None, progress: bool = True
) -> tuple[int, Config]:
    """Re-run post-processing from the kept EXRs with new ``postprocess.*`` settings; no rendering.

    Updates each image, its record (parameters and checksums) and the dataset's provenance (the new settings and
    a history entry). Returns (frames processed, new config).
    """
    from .config import apply_overrides
    from .exr import read_render_exr
    from .postprocess import encode_image, postprocess, postprocess_params

    root = Path(root)
    old = load_dataset_config(root)
    ov = list(overrides)
    for item in ov:
        key = item.split("=", 1)[0].strip()
        if not key.startswith("postprocess."):
            raise ConfigError([("--set", key, "only postprocess.* settings can change here (the render is reused)")])
    data = apply_overrides(old.to_dict(), ov)
    cfg = parse_config(data, str(root / PROVENANCE_FILE) + " (with --set)")
    layout = DatasetLayout.from_config(root, cfg)
    rng_frames = frames if frames is not None else range(cfg.dataset.frames)
    params = postprocess_params(cfg.postprocess)
    todo = []
    for k in rng_frames:
        rp = layout.record_path(_name(k, cfg))
        if rp.is_file():
            todo.append(rp)
    no_exr = [layout.exr_path(p.name) for p in todo if not layout.exr_path(p.name).is_file()]
    if no_exr:
        raise ConfigError(
            [
                (
                    str(no_exr[0]),
                    "",
                    f"{len(no_exr)} rendered frames have no EXR (output.keep_exr was off): re-render them",
                )
            ]
        )
    bar = _progress(len(todo), progress, "postprocess")
    for rp in todo:
        rec = json.loads(rp.read_text())
        result = read_render_exr(layout.exr_path(rec["filename"]))
        img = postprocess(
            result.color, cfg.postprocess, frame_generator(cfg.dataset.seed, rec["frame_index"], "postprocess")
        )
        data_b = encode_image(img, cfg.output.image_format, cfg.postprocess.jpeg_quality)
        ip = layout.image_path(rec["split"], rec["filename"])
        atomic_write_bytes(ip, data_b)
        rec["files"][str(ip.relative_to(root))] = hashlib.sha256(data_b).hexdigest()
        rec.setdefault("sizes", {})[str(ip.relative_to(root))] = len(data_b)
        rec["postprocess"] = params
        atomic_write_text(rp, json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n")
        bar.update(1)
    bar.close()
    prov_path = root / PROVENANCE_FILE
    prov = json.loads(prov_path.read_text())
    prov.setdefault("postprocess_history", []).append(
        {"date": _now(), "overrides": ov, "frames": len(todo), "params": params}
    )
    prov["config"] = cfg.to_dict()
    atomic_write_text(prov_path, json.dumps(prov, indent=2) + "\n")
    for mp in (layout.work_dir / "manifests").glob("shard-*.json"):  # keep manifests' checksums current
        man = json.loads(mp.read_text())
        for k, e in man.get("frames", {}).items():
            rp = layout.record_path(_name(int(k), cfg))
            if e.get("status") == "done" and rp.is_file():
                r = json.loads(rp.read_text())
                e["files"], e["sizes"] = r["files"], r.get("sizes", {})
        atomic_write_text(mp, json.dumps(man, indent=1) + "\n")
    return len(todo), cfg
