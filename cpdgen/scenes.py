"""Scene descriptions (``scenes/<name>.yaml``): what surrounds the target. Pure data; backends build them."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from .schema import ConfigError, build, fld

__all__ = ["SCENES_DIR", "AtmosphereMeta", "SceneMeta", "available_scenes", "load_scene"]

#: Folder of the scene files that ship with cpdgen (``$CPDGEN_SCENES`` overrides).
SCENES_DIR = Path(os.environ.get("CPDGEN_SCENES", Path(__file__).resolve().parents[1] / "scenes"))


@dataclass(frozen=True)
class AtmosphereMeta:
    """Atmosphere shell with exponential density."""

    thickness_km: float = fld(60.0, gt=0, le=1000, units="km", doc="Shell thickness above the surface.")
    scale_height_km: float = fld(8.0, gt=0, le=100, units="km", doc="Density scale height.")
    density: float = fld(1.0, ge=0, le=100, doc="Density multiplier at the surface.")
    layers: int = fld(
        4, ge=1, le=32, doc="Nested homogeneous shells approximating the exponential profile (quality `high`)."
    )
    limb_strength: float = fld(
        1.0, ge=0, le=10, doc="Opacity of the limb-glow shell at grazing angles (quality `standard`)."
    )


@dataclass(frozen=True)
class LampMeta:
    """A point lamp (lab scenes), camera frame."""

    position_cam_m: tuple[float, float, float] = fld((5.0, -5.0, 0.0), units="m", doc="Lamp position, camera frame.")
    power_w: float = fld(5.0e5, gt=0, units="W", doc="Lamp power.")
    radius_m: float = fld(0.1, ge=0, units="m", doc="Lamp radius (soft shadows).")


@dataclass(frozen=True)
class SceneMeta:
    """A scene: the Earth (or not), clouds, atmosphere, background and lights."""

    schema_version: int = fld(doc="Scene schema version (1).")
    name: str = fld(doc="Scene name.")
    description: str = fld("", doc="Free text.")
    earth: bool = fld(False, doc="Whether the scene has the Earth (position and rotation from the sampler).")
    sun: bool = fld(True, doc="Whether the sun lamp lights the scene.")
    clouds: bool = fld(True, doc="Cloud shell (when the render quality asks for it).")
    cloud_altitude_km: float = fld(10.0, gt=0, le=100, units="km", doc="Altitude of the cloud shell.")
    atmosphere: AtmosphereMeta = fld(factory=AtmosphereMeta, doc="Atmosphere shell.")
    lamp: LampMeta | None = fld(None, doc="Point lamp (lab scenes).")
    world_strength: float = fld(0.0, ge=0, doc="Background (world) emission; 0 is black space.")

    def check(self) -> list[tuple[str, str]]:
        if self.schema_version != 1:
            return [("schema_version", f"got {self.schema_version}; expected 1")]
        return []


def available_scenes() -> list[str]:
    """Names of the scene files in :data:`SCENES_DIR`."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


@functools.lru_cache(maxsize=16)
def load_scene(name: str) -> SceneMeta:
    """Load ``scenes/<name>.yaml`` (or a path to a yaml). Raises ConfigError naming the file."""
    p = Path(name) if name.endswith((".yaml", ".yml")) else SCENES_DIR / f"{name}.yaml"
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(
            [(str(p), "", f"scene not found; expected one of: {', '.join(available_scenes())}")]
        ) from None
    except yaml.YAMLError as exc:
        raise ConfigError([(str(p), "", f"not valid YAML: {exc}")]) from None
    return build(SceneMeta, data, str(p))
