"""The sun's colour: a blackbody spectrum seen by the CIE 1931 observer, in linear Rec.709 (pure, no bpy).

Used by the render backends to colour the sun lamp; the lamp's *strength* carries the irradiance (W/m^2), so the
colour is normalised to luminance 1.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

__all__ = ["blackbody_rgb"]

_REC709_LUMA = np.array([0.2126, 0.7152, 0.0722])


@functools.lru_cache(maxsize=64)
def _blackbody_rgb_cached(temperature_k: float) -> tuple[float, float, float]:
    with warnings.catch_warnings():  # colour-science warns that matplotlib is missing; it is not needed here
        warnings.simplefilter("ignore")
        import colour  # colour-science; imported lazily (it is slow to import)

    shape = colour.SpectralShape(360, 830, 1)
    sd = colour.sd_blackbody(temperature_k, shape)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    xyz = np.asarray(colour.sd_to_XYZ(sd, cmfs=cmfs, method="Integration"), dtype=np.float64)
    xyz = xyz / xyz[1]  # luminance 1
    # XYZ -> linear sRGB (Rec.709 primaries, D65 white) without chromatic adaptation: the render's working space.
    rgb = np.asarray(
        colour.XYZ_to_RGB(xyz, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_encoding=False), dtype=np.float64
    )
    rgb = rgb / float(rgb @ _REC709_LUMA)  # exact luminance 1 in the working space
    return float(rgb[0]), float(rgb[1]), float(rgb[2])


def blackbody_rgb(temperature_k: float) -> np.ndarray:
    """Linear Rec.709 RGB of a blackbody at ``temperature_k``, normalised to luminance 1.

    The spectrum is Planck's law (colour-science ``sd_blackbody``, 360-830 nm at 1 nm) integrated against the
    CIE 1931 2-degree colour-matching functions, then converted XYZ -> linear sRGB (D65 white, no chromatic
    adaptation, no transfer function). Luminance ``0.2126 R + 0.7152 G + 0.0722 B`` equals 1.

    Args:
        temperature_k: blackbody temperature, kelvin (e.g. 5778 for the sun).

    Returns:
        (3,) float64 linear RGB. Components can be slightly negative for very hot or cold temperatures (outside
        the sRGB gamut); they are returned as computed.
    """
    if not np.isfinite(temperature_k) or temperature_k <= 0:
        raise ValueError(f"temperature_k must be a positive finite number, got {temperature_k!r}")
    return np.array(_blackbody_rgb_cached(float(temperature_k)), dtype=np.float64)
