"""Deterministic parametric builders of the shipped spacecraft assets (meshes and textures).

Run ``python -m cpdgen.asset_build [--out assets]`` to (re)write::

    <out>/cosmo/cosmo.glb   <out>/cosmo/textures/{mli_normal,solar_cell_color,solar_cell_height}.png
    <out>/tango/tango.glb   <out>/tango/textures/  (byte-identical copies of the same three textures)

The ``asset.yaml`` files are hand-written and are not touched; the geometry here agrees exactly with them (the
keypoints are vertices of the geometry). Every part is one node + geometry named after the part, in the body frame
at hinge angle 0, metres, with outward normals and UV coordinates:

* box faces are mapped with a right-handed tangent frame (``t x b = n``), so tangent-space normal maps are not
  mirrored; the MLI normal map tiles every :data:`MLI_TILE_M` metres;
* the solar-array plates are mapped so that one texture tile (:data:`CELLS_PER_TILE` x :data:`CELLS_PER_TILE`
  cells) covers an integer number of cells of ~0.15 m, starting at a plate edge.

UVs are stored as trimesh keeps them (OpenGL: origin at the image's bottom left; trimesh flips v for glTF). The GLB
carries plain PBR preview materials named after the part's ``material``; the textures are separate PNGs that the
render backends attach by material name (see :func:`cpdgen.mesh.material_textures`).

All randomness comes from fixed seeds through ``numpy.random.default_rng``: building twice gives byte-identical
files.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CELLS_PER_TILE",
    "MLI_TILE_M",
    "build_assets",
    "build_cosmo_parts",
    "build_tango_parts",
    "main",
    "mli_normal_map",
    "solar_cell_textures",
    "write_glb",
]

log = logging.getLogger(__name__)

#: Metres covered by one tile of the MLI normal map (box mapping on the bodies).
MLI_TILE_M = 0.5
#: Solar cells per texture tile along each texture axis.
CELLS_PER_TILE = 8
#: Pixels per cell in the solar-cell textures (1024 x 1024 tiles).
CELL_PX = 128
#: Size of the MLI normal map, pixels.
MLI_PX = 512
#: Solar cell size (along u, along v), metres: COSMO plates are 20 x 10 cells, Tango's panel 5 x 5.
COSMO_CELL_M = (0.15, 0.14)
TANGO_CELL_M = (0.148, 0.154)
#: Default max edge length of box grid faces (keeps triangles small for distorted projections).
MAX_EDGE_M = 0.5

_SEED_MLI = 0x4D4C49  # "MLI"
_SEED_CELLS = 0x43454C  # "CEL"

#: Preview PBR materials written into the GLB: (base colour RGBA 0..1, metallic, roughness).
PREVIEW_MATERIALS: dict[str, tuple[tuple[float, float, float, float], float, float]] = {
    "mli": ((0.83, 0.62, 0.24, 1.0), 1.0, 0.35),
    "sar_panel": ((0.78, 0.78, 0.76, 1.0), 0.0, 0.6),
    "solar_cell": ((0.06, 0.09, 0.26, 1.0), 0.2, 0.15),
    "metal": ((0.8, 0.8, 0.82, 1.0), 1.0, 0.3),
    "default": ((0.7, 0.7, 0.7, 1.0), 0.0, 0.5),
}


def _trimesh() -> Any:
    try:
        import trimesh
    except ImportError as exc:  # pragma: no cover
        raise ImportError("cpdgen.asset_build needs trimesh: pip install 'cpdgen[assets]'") from exc
    return trimesh


# ------------------------------------------------------------------------------------------------------------------
# Primitives: (vertices (V,3), faces (F,3), normals (V,3), uv (V,2)) with split vertices at sharp edges
# ------------------------------------------------------------------------------------------------------------------
@dataclass
class _Geom:
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv: np.ndarray

    @staticmethod
    def concat(parts: list[_Geom]) -> _Geom:
        offs = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return _Geom(
            np.concatenate([p.vertices for p in parts]),
            np.concatenate([p.faces + o for p, o in zip(parts, offs)]),
            np.concatenate([p.normals for p in parts]),
            np.concatenate([p.uv for p in parts]),
        )


_X, _Y, _Z = np.eye(3)
# (axis, sign) of the face normal -> (t, b) in-plane axes with t x b = n.
_FACE_FRAMES = {
    (0, +1): (_Y, _Z),
    (0, -1): (-_Y, _Z),
    (1, +1): (-_X, _Z),
    (1, -1): (_X, _Z),
    (2, +1): (_X, _Y),
    (2, -1): (_X, -_Y),
}


def _box(
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    *,
    max_edge: float = MAX_EDGE_M,
    min_segments: tuple[int, int, int] = (1, 1, 1),
    uv_scale: tuple[float, float] = (1.0, 1.0),
    uv_origin: tuple[float, float, float] | None = None,
) -> _Geom:
    """Closed axis-aligned box ``[lo, hi]`` with gridded faces, flat outward normals and planar UVs per face.

    Each axis is split into ``max(min_segments, ceil(extent / max_edge))`` equal segments (shared by the faces that
    meet along it, so the box is watertight once coincident vertices are merged). UV per face:
    ``u = (p - uv_origin) . t / uv_scale[0]``, ``v = (p - uv_origin) . b / uv_scale[1]``.
    """
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    origin = lo_a if uv_origin is None else np.asarray(uv_origin, dtype=np.float64)
    segs = [max(int(min_segments[k]), math.ceil((hi_a[k] - lo_a[k]) / max_edge - 1e-9)) for k in range(3)]
    coords = [np.linspace(lo_a[k], hi_a[k], segs[k] + 1) for k in range(3)]
    coords = [np.concatenate([[lo_a[k]], c[1:-1], [hi_a[k]]]) for k, c in enumerate(coords)]  # exact end values
    geoms = []
    for (k, s), (t, b) in _FACE_FRAMES.items():
        it, ib = int(np.argmax(np.abs(t))), int(np.argmax(np.abs(b)))
        ct = coords[it] if t[it] > 0 else coords[it][::-1]
        cb = coords[ib] if b[ib] > 0 else coords[ib][::-1]
        nt, nb = len(ct), len(cb)
        P = np.empty((nt, nb, 3))
        P[..., k] = hi_a[k] if s > 0 else lo_a[k]
        P[..., it] = ct[:, None]
        P[..., ib] = cb[None, :]
        V = P.reshape(-1, 3)
        idx = np.arange(nt * nb).reshape(nt, nb)
        p00, p10, p11, p01 = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        F = np.concatenate([np.stack([p00, p10, p11], -1).reshape(-1, 3), np.stack([p00, p11, p01], -1).reshape(-1, 3)])
        n = np.zeros(3)
        n[k] = s
        rel = V - origin
        uv = np.stack([rel @ t / uv_scale[0], rel @ b / uv_scale[1]], axis=1)
        geoms.append(_Geom(V, F, np.broadcast_to(n, V.shape).copy(), uv))
    return _Geom.concat(geoms)


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, sections: int = 16, uv_scale: float = 0.1) -> _Geom:
    """Closed cylinder from ``p0`` to ``p1`` (the cap centres are vertices), smooth sides, flat caps."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    d = axis / length
    helper = _X if abs(d[0]) < 0.9 else _Y
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)  # (e1, e2, d) right-handed
    ang = 2 * np.pi * np.arange(sections + 1) / sections
    ang[-1] = 0.0  # seam vertex at exactly the same position as the first
    rho = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2  # (n+1, 3)
    ring0, ring1 = p0 + radius * rho, p1 + radius * rho
    n = sections
    # Sides: vertices [ring0 (n+1), ring1 (n+1)].
    Vs = np.concatenate([ring0, ring1])
    Ns = np.concatenate([rho, rho])
    u = np.arange(n + 1) / n
    UVs = np.concatenate([np.stack([u, np.zeros(n + 1)], 1), np.stack([u, np.full(n + 1, length / uv_scale)], 1)])
    k = np.arange(n)
    Fs = np.concatenate([np.stack([k, k + 1, n + 1 + k + 1], 1), np.stack([k, n + 1 + k + 1, n + 1 + k], 1)])
    side = _Geom(Vs, Fs, Ns, UVs)
    caps = []
    for centre, sgn, ring in ((p1, +1, ring1), (p0, -1, ring0)):
        V = np.concatenate([centre[None], ring[:n]])
        kk = np.arange(n)
        nxt = (kk + 1) % n
        F = (
            np.stack([np.zeros(n, int), 1 + kk, 1 + nxt], 1)
            if sgn > 0
            else np.stack([np.zeros(n, int), 1 + nxt, 1 + kk], 1)
        )
        rel = V - centre
        uv = np.stack([rel @ e1, rel @ e2], 1) / uv_scale + 0.5
        caps.append(_Geom(V, F, np.broadcast_to(sgn * d, V.shape).copy(), uv))
    return _Geom.concat([side, *caps])


def _to_trimesh(g: _Geom, material: str) -> Any:
    trimesh = _trimesh()
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    color, metallic, roughness = PREVIEW_MATERIALS.get(material, PREVIEW_MATERIALS["default"])
    mat = PBRMaterial(
        name=material,
        baseColorFactor=[int(round(c * 255)) for c in color],
        metallicFactor=metallic,
        roughnessFactor=roughness,
    )
    return trimesh.Trimesh(
        vertices=g.vertices,
        faces=g.faces.astype(np.int64),
        vertex_normals=g.normals,
        visual=TextureVisuals(uv=g.uv, material=mat),
        process=False,
    )


# ------------------------------------------------------------------------------------------------------------------
# The two spacecraft
# ------------------------------------------------------------------------------------------------------------------
def _cell_uv_scale(cell_m: tuple[float, float]) -> tuple[float, float]:
    return (CELLS_PER_TILE * cell_m[0], CELLS_PER_TILE * cell_m[1])


def build_cosmo_parts() -> dict[str, Any]:
    """COSMO-SkyMed-like satellite: ``{part: trimesh.Trimesh}`` (body frame, metres, hinge angle 0).

    body: box x in [-0.9, 0.9], y in [-0.75, 0.75], z in [-1.5, 1.5] plus a star-tracker stub (-x face) and a
    thruster stub (-z face), both away from the corners, and an X-band antenna (a 1 m boom off the -x face at
    (y, z) = (0.4, 1.0) ending in a 0.9 m disc) that breaks the half-turn symmetry about x; sar_antenna: plate
    x in [0.9, 1.05], y in [-0.7, 0.7], z in [-2.85, 2.85]; panel_pos_y / panel_neg_y: a boom (radius 1.8 cm, on
    the hinge axis) from the body side (|y| = 0.75) into a 4 cm plate |y| in [1.05, 4.05], z in [-0.7, 0.7],
    x in [-0.02, 0.02] whose x grid has a
    vertex line at x = 0, so the tip keypoints (0, +-4.05, +-0.7) are vertices.
    """
    body = _Geom.concat(
        [
            _box((-0.9, -0.75, -1.5), (0.9, 0.75, 1.5), uv_scale=(MLI_TILE_M, MLI_TILE_M)),
            _cylinder(np.array([-0.89, 0.45, 1.1]), np.array([-1.02, 0.45, 1.1]), 0.06, uv_scale=MLI_TILE_M),
            _cylinder(np.array([0.3, 0.3, -1.49]), np.array([0.3, 0.3, -1.6]), 0.05, uv_scale=MLI_TILE_M),
            # X-band downlink antenna: a boom off the -x face near the +y/+z edge and a dish-like disc at its end.
            # Without it the target is symmetric under a half turn about x ((x, y, z) -> (x, -y, -z) maps body,
            # SAR antenna and the two wings onto each other), so its pose is ambiguous in a single image.
            _cylinder(np.array([-0.89, 0.4, 1.0]), np.array([-1.9, 0.4, 1.0]), 0.05, uv_scale=MLI_TILE_M),
            _cylinder(np.array([-1.9, 0.4, 1.0]), np.array([-1.96, 0.4, 1.0]), 0.45, sections=24, uv_scale=MLI_TILE_M),
        ]
    )
    sar = _box((0.9, -0.7, -2.85), (1.05, 0.7, 2.85), uv_scale=(1.0, 1.0))
    cell_scale = _cell_uv_scale(COSMO_CELL_M)
    parts = {"body": (body, "mli"), "sar_antenna": (sar, "sar_panel")}
    for name, s in (("panel_pos_y", 1.0), ("panel_neg_y", -1.0)):
        y_in, y_out = 1.05 * s, 4.05 * s
        plate = _box(
            (-0.02, min(y_in, y_out), -0.7),
            (0.02, max(y_in, y_out), 0.7),
            min_segments=(2, 1, 1),
            uv_scale=cell_scale,
        )
        boom = _cylinder(np.array([0.0, 0.75 * s, 0.0]), np.array([0.0, 1.07 * s, 0.0]), 0.018, uv_scale=1.0)
        parts[name] = (_Geom.concat([plate, boom]), "solar_cell")
    return {n: _to_trimesh(g, m) for n, (g, m) in parts.items()}


#: Tango antenna (base on the body side, tip keypoint); rods start 1.5 cm inside the body.
TANGO_ANTENNAS = (
    ((-0.30, 0.304, 0.22), (-0.5427, 0.4877, 0.2535)),
    ((0.30, 0.304, 0.22), (0.5427, 0.4877, 0.2591)),
    ((0.26, -0.264, 0.22), (0.305, -0.579, 0.2515)),
)
TANGO_ROD_RADIUS_M = 0.01


def build_tango_parts() -> dict[str, Any]:
    """Tango-like spacecraft in SLAB's Tango frame: ``{part: trimesh.Trimesh}`` (metres).

    body: box x in [-0.37, 0.37], y in [-0.264, 0.304], z in [0, 0.3015] (bottom corners = keypoints);
    solar_panel: plate x in [-0.37, 0.37], y in [-0.385, 0.385], z in [0.3015, 0.3215] (top corners = keypoints);
    antennas: three rods of radius 1 cm from the body's +y / -y sides to the tip keypoints (cap centres).
    """
    body = _box((-0.37, -0.264, 0.0), (0.37, 0.304, 0.3015), max_edge=0.2, uv_scale=(MLI_TILE_M, MLI_TILE_M))
    panel = _box((-0.37, -0.385, 0.3015), (0.37, 0.385, 0.3215), max_edge=0.2, uv_scale=_cell_uv_scale(TANGO_CELL_M))
    rods = []
    for base, tip in TANGO_ANTENNAS:
        base_a, tip_a = np.asarray(base), np.asarray(tip)
        d = (tip_a - base_a) / np.linalg.norm(tip_a - base_a)
        rods.append(_cylinder(base_a - 0.015 * d, tip_a, TANGO_ROD_RADIUS_M, sections=12, uv_scale=0.1))
    parts = {"body": (body, "mli"), "solar_panel": (panel, "solar_cell"), "antennas": (_Geom.concat(rods), "metal")}
    return {n: _to_trimesh(g, m) for n, (g, m) in parts.items()}


def write_glb(parts: dict[str, Any], path: Path) -> None:
    """Write ``{part: trimesh.Trimesh}`` as a GLB with one node + geometry per part, named after it."""
    trimesh = _trimesh()
    scene = trimesh.Scene()
    for name, mesh in parts.items():
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    data = scene.export(file_type="glb", include_normals=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


# ------------------------------------------------------------------------------------------------------------------
# Textures
# ------------------------------------------------------------------------------------------------------------------
def _periodic_noise(shape: tuple[int, int], beta: float, rng: np.random.Generator) -> np.ndarray:
    """Tileable fractal noise (power spectrum ~ f^-beta), zero mean, unit std."""
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    spec = rng.normal(size=(h, w // 2 + 1)) + 1j * rng.normal(size=(h, w // 2 + 1))
    spec *= f ** (-beta / 2)
    spec[0, 0] = 0.0
    out = np.fft.irfft2(spec, s=shape)
    return out / out.std()


def mli_normal_map(size: int = MLI_PX, seed: int = _SEED_MLI) -> np.ndarray:
    """Tileable crumpled-foil tangent-space normal map, (size, size, 3) uint8, OpenGL convention (+Y green up).

    Slopes are a sum of three octaves of periodic Voronoi facets (each cell a random planar facet, as crumpled
    foil) plus fine fractal wrinkles, slightly blurred for anti-aliasing; ``n = normalise(-dh/du, -dh/dv, 1)``.
    """
    from scipy.ndimage import gaussian_filter
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:size, 0:size]
    uv = np.stack([(cols + 0.5) / size, 1.0 - (rows + 0.5) / size], axis=-1).reshape(-1, 2)
    grad = np.zeros((size * size, 2))
    for n_sites, sigma in ((120, 0.2), (500, 0.14), (2000, 0.08)):
        sites = rng.random((n_sites, 2))
        slopes = rng.normal(0.0, sigma, size=(n_sites, 2))
        _, idx = cKDTree(sites, boxsize=1.0).query(uv)
        grad += slopes[idx]
    grad = grad.reshape(size, size, 2)
    h = _periodic_noise((size, size), 4.0, rng) * 0.6 / size  # height in tile units
    dh_du = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * size / 2
    dh_dv = -(np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) * size / 2  # v grows upwards (rows downwards)
    grad += np.stack([dh_du, dh_dv], axis=-1) * 8.0
    grad = gaussian_filter(grad, sigma=(0.7, 0.7, 0), mode="wrap")
    n = np.concatenate([-grad, np.ones((size, size, 1))], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.clip(np.round((n * 0.5 + 0.5) * 255), 0, 255).astype(np.uint8)


def solar_cell_textures(
    cells: int = CELLS_PER_TILE, cell_px: int = CELL_PX, seed: int = _SEED_CELLS
) -> tuple[np.ndarray, np.ndarray]:
    """Tileable solar-cell textures: colour (H, W, 3) uint8 and height (H, W) uint8, H = W = cells * cell_px.

    Dark blue cells (per-cell tint) with two clipped corners, a busbar along one edge and thin silver fingers,
    separated by 2-px dark gaps (1 px on each side of every cell boundary, so the tile repeats seamlessly). Height:
    gaps 0, cells 180, metallisation 215.
    """
    rng = np.random.default_rng(seed)
    size = cells * cell_px
    rows, cols = np.mgrid[0:size, 0:size]
    a, b = cols % cell_px, rows % cell_px  # position inside the cell (column, row)
    ci, cj = rows // cell_px, cols // cell_px
    cut = max(2, cell_px // 10)
    gap = (a == 0) | (a == cell_px - 1) | (b == 0) | (b == cell_px - 1)
    gap |= (a + b < cut) | ((cell_px - 1 - a) + b < cut)  # clipped top corners
    busbar = (b >= 3) & (b < 3 + max(2, cell_px // 32))
    fingers = (a % 8 == 4) & (b >= 3)
    busbar2 = (a >= cell_px // 2 - 1) & (a <= cell_px // 2) & (b >= 3)  # a thin central collector
    metal = (busbar | fingers | busbar2) & ~gap
    tint = rng.normal(0.0, 1.0, size=(cells, cells, 3)) * np.array([3.0, 4.0, 7.0])
    base = np.array([20.0, 30.0, 78.0]) + tint[ci, cj]
    # Gentle diagonal sheen inside each cell (structure of the anti-reflection coating).
    sheen = ((a + b) / (2.0 * cell_px) - 0.5)[..., None] * np.array([4.0, 6.0, 10.0])
    color = base + sheen
    color = np.where(gap[..., None], np.array([34.0, 34.0, 40.0]), color)
    color = np.where(metal[..., None], np.array([188.0, 190.0, 198.0]), color)
    height = np.where(gap, 0, np.where(metal, 215, 180))
    return np.clip(np.round(color), 0, 255).astype(np.uint8), height.astype(np.uint8)


def _write_png(arr: np.ndarray, path: Path) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path, format="PNG", optimize=False, compress_level=9)


# ------------------------------------------------------------------------------------------------------------------
# Driver
# ------------------------------------------------------------------------------------------------------------------
#: Hinges of the generated parts (must agree with the asset.yaml files): part -> (axis, origin).
HINGES: dict[str, dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]] = {
    "cosmo": {"panel_pos_y": ((0.0, 1.0, 0.0), (0.0, 0.75, 0.0)), "panel_neg_y": ((0.0, 1.0, 0.0), (0.0, -0.75, 0.0))},
    "tango": {},
}


def _radius(parts: dict[str, Any], hinges: dict[str, Any]) -> float:
    from .mesh import swept_radius

    r = 0.0
    for name, mesh in parts.items():
        h = hinges.get(name)
        r = max(r, swept_radius(mesh.vertices) if h is None else swept_radius(mesh.vertices, h[0], h[1]))
    return r


def build_assets(out: Path | str, textures: bool = True) -> dict[str, float]:
    """Write both assets' GLBs (and textures) under ``out``; returns ``{asset: true bounding radius, metres}``."""
    out = Path(out)
    builders = {"cosmo": build_cosmo_parts, "tango": build_tango_parts}
    radii = {}
    tex: dict[str, np.ndarray] = {}
    if textures:
        color, height = solar_cell_textures()
        tex = {"mli_normal.png": mli_normal_map(), "solar_cell_color.png": color, "solar_cell_height.png": height}
    for name, builder in builders.items():
        parts = builder()
        write_glb(parts, out / name / f"{name}.glb")
        radii[name] = _radius(parts, HINGES[name])
        for fname, arr in tex.items():
            _write_png(arr, out / name / "textures" / fname)
        log.info("wrote %s (true bounding radius %.4f m)", out / name / f"{name}.glb", radii[name])
    return radii


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cpdgen.asset_build", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "assets"), help="assets folder")
    parser.add_argument("--no-textures", action="store_true", help="write only the GLB meshes")
    args = parser.parse_args(argv)
    radii = build_assets(args.out, textures=not args.no_textures)
    for name, r in radii.items():
        sys.stdout.write(f"{name}: {Path(args.out) / name / (name + '.glb')}  true bounding radius {r:.4f} m\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
