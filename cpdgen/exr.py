"""OpenEXR I/O (no bpy): Blender 5's multilayer render output and cpdgen's own canonical EXR of a render.

Blender 5.0 writes a multilayer EXR as a *multi-part* file, one part per pass, with channels named
``<ViewLayer>.<Pass>.<Channel>`` (``ViewLayer.Combined.R``, ``ViewLayer.Depth.Z``, ``ViewLayer.Object Index.X``);
OpenEXR's ``File.channels()`` only sees the first part, so every part is read here.

cpdgen's canonical EXR of a :class:`~cpdgen.frame.RenderResult` is one single-part scanline file, ZIP (lossless):

========  ======  ==============================================================
channel   type    content
========  ======  ==============================================================
R, G, B   FLOAT   linear colour (Rec.709 primaries, scene-referred)
Z         FLOAT   planar depth (camera z, metres); ``inf`` on background
part      UINT    part index (0 background, 1..P target parts, 255 Earth)
========  ======  ==============================================================

with string header attributes ``cpdgen.part_names``, ``cpdgen.info`` (JSON), ``cpdgen.backend`` and
``cpdgen.render_seconds``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .frame import RenderResult

__all__ = ["read_blender_multilayer", "read_exr_channels", "read_exr_header", "read_render_exr", "write_render_exr"]

#: Blender's background depth (no hit); anything at or beyond this is "no surface".
BLENDER_BACKGROUND_DEPTH = 1.0e10


def _openexr() -> Any:
    try:
        import OpenEXR
    except ModuleNotFoundError as exc:  # pragma: no cover - depends on the environment
        raise ModuleNotFoundError("cpdgen.exr needs the OpenEXR Python bindings: pip install 'OpenEXR>=3.2'") from exc
    return OpenEXR


def read_exr_channels(path: str | Path, header: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Every channel of every part of an EXR file, by full channel name.

    Args:
        path: EXR file (single- or multi-part).
        header: if given, filled with the first part's header attributes.

    Returns:
        dict channel name -> (H, W) array (float32 / float16 / uint32 as stored).
    """
    OpenEXR = _openexr()
    out: dict[str, np.ndarray] = {}
    f = OpenEXR.File(str(path), separate_channels=True)
    for part in f.parts:
        for name, ch in part.channels.items():
            out[name] = np.array(ch.pixels, copy=True)
    if header is not None and f.parts:
        header.update(f.parts[0].header)
    return out


def read_exr_header(path: str | Path) -> dict[str, Any]:
    """Header attributes of the first part of an EXR file (name -> value as the bindings return it)."""
    OpenEXR = _openexr()
    f = OpenEXR.File(str(path), separate_channels=True)  # header_only does not list the parts of a multi-part file
    return dict(f.parts[0].header)


def _find(channels: dict[str, np.ndarray], pass_name: str, chan: str) -> np.ndarray | None:
    suffix = f".{pass_name}.{chan}"
    for name, px in channels.items():
        if name.endswith(suffix) or name == f"{pass_name}.{chan}":
            return px
    return None


def read_blender_multilayer(
    path: str | Path, header: dict[str, Any] | None = None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Read a Blender multilayer EXR (Blender 5: multi-part, one part per pass).

    Args:
        path: the file Blender wrote with ``media_type='MULTI_LAYER_IMAGE'``.
        header: if given, filled with the first part's header (Blender adds ``RenderTime``,
            ``cycles.<ViewLayer>.render_time``, ``cycles.<ViewLayer>.samples`` ...).

    Returns:
        ``(color, depth, object_index)``: color (H, W, 3) float32 linear (the ``Combined`` pass, alpha dropped);
        depth (H, W) float32 planar camera z in metres (``Depth.Z``; Blender writes 1e10 where nothing was hit),
        or None if the pass is absent; object_index (H, W) float32 (``Object Index.X``, exact integers), or None.

    Raises:
        KeyError: the file has no ``Combined`` pass.
    """
    ch = read_exr_channels(path, header)
    rgb = [_find(ch, "Combined", c) for c in "RGB"]
    if any(c is None for c in rgb):
        raise KeyError(f"{path}: no Combined.R/G/B channels; found {sorted(ch)}")
    color = np.stack([c.astype(np.float32, copy=False) for c in rgb], axis=-1)  # type: ignore[union-attr]
    depth = _find(ch, "Depth", "Z")
    index = _find(ch, "Object Index", "X")
    if index is None:
        index = _find(ch, "IndexOB", "X")
    return (
        color,
        None if depth is None else depth.astype(np.float32, copy=False),
        None if index is None else index.astype(np.float32, copy=False),
    )


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_render_exr(path: str | Path, result: RenderResult) -> None:
    """Write a :class:`RenderResult` as cpdgen's canonical EXR (lossless ZIP; see the module docstring).

    Args:
        path: output file (parent folder must exist).
        result: the render; ``color`` (H, W, 3), ``depth`` (H, W), ``part_index`` (H, W) uint8.
    """
    OpenEXR = _openexr()
    color = np.ascontiguousarray(result.color, dtype=np.float32)
    h, w = color.shape[:2]
    if color.shape != (h, w, 3):
        raise ValueError(f"color must be (H, W, 3), got {color.shape}")
    depth = np.ascontiguousarray(result.depth, dtype=np.float32)
    part = np.ascontiguousarray(result.part_index, dtype=np.uint32)
    if depth.shape != (h, w) or part.shape != (h, w):
        raise ValueError(f"depth {depth.shape} and part_index {part.shape} must be {(h, w)}")
    channels = {
        "R": np.ascontiguousarray(color[..., 0]),
        "G": np.ascontiguousarray(color[..., 1]),
        "B": np.ascontiguousarray(color[..., 2]),
        "Z": depth,
        "part": part,
    }
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "cpdgen.part_names": json.dumps(list(result.part_names)),
        "cpdgen.backend": str(result.backend),
        "cpdgen.render_seconds": repr(float(result.render_seconds)),
        "cpdgen.info": json.dumps(result.info, default=_json_default, allow_nan=True),
    }
    OpenEXR.File(header, channels).write(str(path))


def read_render_exr(path: str | Path) -> RenderResult:
    """Read cpdgen's canonical EXR written by :func:`write_render_exr` (exact round trip)."""
    OpenEXR = _openexr()
    f = OpenEXR.File(str(path), separate_channels=True)
    part0 = f.parts[0]
    hdr = part0.header
    ch = {k: v.pixels for k, v in part0.channels.items()}
    missing = [c for c in ("R", "G", "B", "Z", "part") if c not in ch]
    if missing:
        raise KeyError(f"{path}: not a cpdgen render EXR (missing channels {missing}; found {sorted(ch)})")
    color = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1).astype(np.float32, copy=False)

    def s(key: str, default: str) -> str:
        v = hdr.get(key, default)
        return v.decode() if isinstance(v, bytes) else str(v)

    rs = s("cpdgen.render_seconds", "nan")
    return RenderResult(
        color=color,
        part_index=np.asarray(ch["part"]).astype(np.uint8),
        depth=np.asarray(ch["Z"], dtype=np.float32),
        part_names=tuple(json.loads(s("cpdgen.part_names", "[]"))),
        backend=s("cpdgen.backend", ""),
        render_seconds=float(rs) if rs not in ("nan", "") else math.nan,
        info=json.loads(s("cpdgen.info", "{}")),
    )
