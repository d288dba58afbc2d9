"""Configuration of the simulated operating field: one frozen dataclass per component, all in mm.

Frames: ``world`` is the robot base, z up; the microscope looks straight down (−z). The eye frame sits
on the eye stage, origin at the eye centre, axes parallel to world. Pixels follow OpenCV: u right,
v down, integer values at pixel centres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from sim.tool import RobotConfig

# Disjoint eye-seed sets: a network trained on `train` eyes is measured on `test` eyes only.
EYE_SPLITS: dict[str, range] = {
    "train": range(1000, 2000),
    "val": range(2000, 2050),
    "test": range(3000, 3050),
}


def split_of(eye_seed: int) -> str | None:
    """The split an eye seed belongs to, or None for seeds outside every split."""
    for name, seeds in EYE_SPLITS.items():
        if eye_seed in seeds:
            return name
    return None


@dataclass(frozen=True)
class EyeConfig:
    """The retina is the inner surface of an ellipsoid (a sphere when all semi-axes are equal)."""

    semi_axes: tuple[float, float, float] = (12.7, 12.7, 12.7)  # 25.4 mm diameter
    wall_mm: float = 0.75  # the wall's thickness: the sclera's outer surface (the port) lies this far out
    rim_z: float = 0.0  # the wall ends at this height in the eye frame: open at the front
    mesh_azimuth: int = 128  # mesh segments: chord sag ≤ 4 µm; finer meshes cost render time
    mesh_polar: int = 64
    texture_px: int = (
        1024  # fundus texture side over the eye's xy extent: 25 µm per texel, finer than a pixel
    )

    def __post_init__(self) -> None:
        if not 0 < self.wall_mm < 3:
            raise ValueError(f"bad eye wall: {self}")
        if min(self.semi_axes) <= 0 or not (-min(self.semi_axes[2], 20) < self.rim_z < self.semi_axes[2]):
            raise ValueError(f"bad eye geometry: {self}")
        if self.mesh_azimuth < 16 or self.mesh_polar < 8 or self.texture_px < 64:
            raise ValueError("mesh or texture resolution too coarse")

    @classmethod
    def sphere(cls, diameter_mm: float) -> EyeConfig:
        r = diameter_mm / 2.0
        return cls(semi_axes=(r, r, r))


@dataclass(frozen=True)
class AnatomyConfig:
    """Each eye's size and shape, drawn from its eye seed (uniform, adult human ranges): every episode of an
    eye sees the same eye, and no two eyes need share a size."""

    axial_length_mm: tuple[float, float] = (22.0, 27.0)  # the retina's inner diameter along the optical axis
    equatorial_ratio: tuple[float, float] = (0.96, 1.04)  # each equatorial semi-axis over the axial one
    wall_mm: tuple[float, float] = (0.5, 1.0)  # retina to the sclera's outer surface

    def __post_init__(self) -> None:
        lo_ok = self.axial_length_mm[0] > 10 and self.equatorial_ratio[0] > 0.8 and self.wall_mm[0] > 0
        hi_ok = self.axial_length_mm[1] < 40 and self.equatorial_ratio[1] < 1.25 and self.wall_mm[1] < 3
        ordered = all(lo <= hi for lo, hi in (self.axial_length_mm, self.equatorial_ratio, self.wall_mm))
        if not (lo_ok and hi_ok and ordered):
            raise ValueError(f"bad anatomy ranges: {self}")


@dataclass(frozen=True)
class CameraConfig:
    """A top-down microscope: pinhole at ``distance_mm`` above the eye centre, scale set at the pole."""

    width: int = 640
    height: int = 480
    mm_per_px_at_pole: float = 0.04  # the paper: the 0.32 mm tip spans 8 px
    distance_mm: float = 150.0  # camera height above the nominal eye centre

    def __post_init__(self) -> None:
        if self.width < 32 or self.height < 32 or self.mm_per_px_at_pole <= 0 or self.distance_mm <= 20:
            raise ValueError(f"bad camera: {self}")


@dataclass(frozen=True)
class LensConfig:
    """Image-space model of the refractive lens, mapping a displayed pixel to its pinhole pixel.

    Coordinates are normalized by half the image width about the image centre. The map undoes a
    similarity (shift, rotation, scale) and then applies radial (k1, k2) and tangential (p1, p2) terms.
    """

    k1: float = -0.04
    k2: float = 0.005
    p1: float = 0.0
    p2: float = 0.0
    shift: tuple[float, float] = (0.0, 0.0)  # normalized
    rotation: float = 0.0  # [rad] about the optical axis
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (0.5 < self.scale < 2.0) or abs(self.k1) > 0.5 or abs(self.k2) > 0.5:
            raise ValueError(f"lens distortion out of range: {self}")


@dataclass(frozen=True)
class LightConfig:
    """The chandelier: a spot light inside the eye near the wall, aimed across the fundus."""

    azimuth: float = 3.3  # [rad] position around the eye's z axis
    elevation: float = -0.30  # [rad] below the eye's equator
    inset_mm: float = 1.5  # inside the wall, so randomized positions stay in the eye
    target: tuple[float, float, float] = (0.0, 0.0, -12.0)  # eye frame
    cutoff_deg: float = 65.0  # wide enough to light the whole field
    diffuse: float = 0.85
    headlight: float = 0.22  # dim coaxial fill of the microscope illuminator

    def __post_init__(self) -> None:
        if not (0 < self.cutoff_deg < 90 and 0 <= self.diffuse <= 1 and 0 <= self.headlight <= 1):
            raise ValueError(f"bad light: {self}")


# where the service rests the tip (at start and each reset), and the bench's near task starts it: the network
# is sure of itself only near the retina, and from the simulator's own 4 mm it is too unsure of any click
SERVICE_START_HEIGHT_MM = 2.0


@dataclass(frozen=True)
class ToolConfig:
    """The needle: 0.32 mm shaft ending in a short cone whose apex is the tool-frame origin."""

    diameter_mm: float = 0.32
    length_mm: float = 40.0
    cone_mm: float = 0.45
    port_azimuth: float = 1.75  # [rad] sclera port on the eye wall, ~90° round from the light
    port_elevation: float = -0.35  # [rad] below the eye's equator
    start_height_mm: float = 4.0  # at each reset the tip rests this far above the retina below the centre

    def __post_init__(self) -> None:
        if not (0 < self.diameter_mm < 2 and self.length_mm > 5 and 0 < self.cone_mm < 3):
            raise ValueError(f"bad tool: {self}")
        if not 0 < self.start_height_mm < 10:
            raise ValueError(f"bad tool: {self}")


@dataclass(frozen=True)
class RandomizationConfig:
    """Per-episode ranges, as in the paper's appendix (uniform, symmetric about the nominal)."""

    eye_xyz_mm: float = 0.5
    lens_xyz_mm: float = 0.5
    lens_rot_deg: float = 3.0
    light_xy_mm: float = 1.0
    light_z_mm: float = 0.5
    light_rot_x_deg: float = 1.5
    light_rot_yz_deg: float = 2.5
    port_elevation_range: tuple[float, float] = (-0.55, -0.2)
    # the port's azimuth is drawn this far round from the light's, either way: near the light or
    # opposite it the shaft would lie over its own shadow
    port_light_gap_deg: tuple[float, float] = (60.0, 135.0)
    radial_k1_range: tuple[float, float] = (-0.06, -0.02)

    def __post_init__(self) -> None:
        if min(self.eye_xyz_mm, self.lens_xyz_mm, self.lens_rot_deg, self.light_xy_mm, self.light_z_mm) < 0:
            raise ValueError("randomization ranges must be non-negative")


@dataclass(frozen=True)
class RenderConfig:
    """How a microscope frame is made. The defaults are the cheap frame that the shipped network is
    shown, 2.3× faster than ``FIRST_RENDER`` (2048² map, 2× MSAA, the retina in the map), on which the
    network does as well (docs/BENCHMARKS.md); a checkpoint records the render it is to be shown
    (``models.checkpoint.checkpoint_render``). The sclera is never rendered (sim.scene.UNRENDERED_GROUP)."""

    shadow_size: int = 1024  # the chandelier's shadow map side [px]; 2048 costs ~6 ms a frame more
    samples: int = 0  # MSAA samples; 0 because 2 (smoother needle edges) is the largest cost, ~35 ms a frame
    # draw the retina into the shadow map; off: inside the convex eye it cannot shadow the light, so it adds
    # only cost (~10–15 ms a frame) and acne where the light grazes the wall
    shell_shadows: bool = False

    def __post_init__(self) -> None:
        if self.shadow_size < 256 or self.samples < 0:
            raise ValueError(f"bad render config: {self}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RenderConfig:
        """From a data card's or checkpoint's record; a setting the record leaves out is FIRST_RENDER's."""
        return cls(**{**asdict(FIRST_RENDER), **d})


# The render of a data card or checkpoint that records none (2048² map, 2× MSAA, the retina in the map).
FIRST_RENDER = RenderConfig(shadow_size=2048, samples=2, shell_shadows=True)


@dataclass(frozen=True)
class SimConfig:
    eye: EyeConfig = field(default_factory=EyeConfig)  # the nominal eye: the camera is set for it
    anatomy: AnatomyConfig | None = field(default_factory=AnatomyConfig)  # None: every eye is ``eye``
    camera: CameraConfig = field(default_factory=CameraConfig)
    lens: LensConfig = field(default_factory=LensConfig)
    light: LightConfig = field(default_factory=LightConfig)
    tool: ToolConfig = field(default_factory=ToolConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
