"""The tasks' settings, one frozen dataclass per concern, composed in ``TaskConfig``.

Units mm, s, px; horizons are in control steps of the robot's dt. Every default is the one chosen on
validation eyes; ``docs/ARCHITECTURE.md`` says why the main ones are what they are and
``docs/BENCHMARKS.md`` what they measure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autonomy.calibration import CalibrationConfig
from autonomy.pixel_tracker import TrackerConfig
from autonomy.shadow import ShadowConfig
from planning.ddp import DDPConfig
from planning.fitting import RansacConfig
from planning.problems import ReachWeights, VesselWeights
from planning.validation import PlanLimits


def _default_limits() -> PlanLimits:
    return PlanLimits(
        max_sclera_mm=0.05, landing_radius_mm=2.0, start_radius_mm=1.0, sclera_recovery_nodes=20
    )


@dataclass(frozen=True)
class FlightConfig:
    """How plans are made and flown: durations, replanning, the solver, the limits each plan is checked on."""

    speed_mm_s: float = 6.0  # nominal mean speed: sets a plan's duration from its length
    min_nodes: int = 40  # the shortest flight that acts on what it sees as it flies (0.4 s: four frames)
    min_blind_nodes: int = 15  # the shortest move that watches nothing (a survey's drop, a retract)
    max_nodes: int = 300  # the longest plan (3 s at dt = 0.01 s)
    replan_every: int = 10  # control steps between perception + replanning (10 Hz at dt = 0.01 s)
    min_replan_nodes: int = (
        10  # a plan's last steps are flown as planned: a replan there is not worth its cost
    )
    min_landing_nodes: int = 5  # the shortest replan of an approach closing in fast
    max_navigate_s: float = 20.0  # an approach not frozen by then (robot time) is a fault
    max_torque: float = 20.0  # commanded torque clamp; force and speed are clamped to ``limits``
    port_replan_mm: float = 0.01  # a flight is replanned when the moving eye has taken the port this far
    # at rest, the tool holds still while the sensed port stays within this of where it was, and follows it
    # in full from twice this on: the trocar's noise (two readings differ by up to ~0.025 mm) moves nothing
    ride_deadband_mm: float = 0.03
    # the roll term keeps DDP from spinning the tool about its shaft to turn it about a moving port
    reach: ReachWeights = field(default_factory=lambda: ReachWeights(sclera=1e4, roll=10.0))
    ddp: DDPConfig = field(default_factory=lambda: DDPConfig(max_iterations=300))  # long first plans converge
    limits: PlanLimits = field(default_factory=_default_limits)  # every plan is validated on these

    def __post_init__(self) -> None:
        if not (
            self.speed_mm_s > 0
            and 0 < self.min_blind_nodes <= self.min_nodes <= self.max_nodes
            and self.replan_every >= 1
        ):
            raise ValueError(f"bad flight settings: {self}")
        if not (
            self.max_navigate_s > 0
            and self.max_torque > 0
            and self.port_replan_mm >= 0
            and self.ride_deadband_mm >= 0
        ):
            raise ValueError(f"bad flight settings: {self}")


@dataclass(frozen=True)
class LandingConfig:
    """How an approach ends: when its goal freezes, how it brakes, when it commits to contact, and how it
    closes in on an estimate too uncertain to land on (staged, or on a localized eye's sphere)."""

    freeze_depth_mm: float = 0.1  # within this depth of the goal its estimate is no longer updated …
    freeze_reach_mm: float = 0.5  # … once this near in 3-D too (a level approach is near in depth early)
    land_decel_mm_s2: float = 2.0  # a landing brakes evenly, no harder: each plan lasts ≥ sqrt(2 d / a)
    land_spread_mm: float = 0.09  # a landing on the network alone touches only on an estimate this certain
    land_looks: int = 4  # frames more a standoff waits for one certain enough before it is refused
    standoff_spreads: float = 2.0  # an uncertain estimate is approached to this many spreads short of it
    approach_stages: int = 0  # times an uncertain first estimate is closed in on; 0: refused before moving
    stage_fraction: float = 1.0 / 3.0  # a stage flies at most this fraction of the way to the estimate
    min_stage_mm: float = 0.25  # a stage shorter than this is not worth the risk: refused
    eye_prior_mm: float = 0.05  # spread of a localized sphere's point as an estimate; 0: it only validates
    eye_standoff_mm: float = 0.3  # on the sphere alone the tool rests this far short of its point
    eye_outlier_mm: float = 0.15  # an estimate further off the localized sphere is left out
    shadow_sigmas: float = 3.0  # the shadow's contact this many spreads off the network's goal: refused

    def __post_init__(self) -> None:
        ok = self.land_spread_mm >= 0 and self.land_looks >= 0 and self.land_decel_mm_s2 >= 0  # NaN fails
        ok = ok and self.freeze_reach_mm >= self.freeze_depth_mm > 0
        if not ok:
            raise ValueError(f"bad landing settings: {self}")
        staging = self.approach_stages >= 0 and self.standoff_spreads > 0 and self.min_stage_mm > 0
        if not (staging and 0 < self.stage_fraction < 1):
            raise ValueError(f"bad approach staging: {self}")
        if not self.shadow_sigmas > 0:
            raise ValueError(f"bad shadow settings: {self}")
        if not (self.eye_prior_mm >= 0 and self.eye_standoff_mm >= 0 and self.eye_outlier_mm > 0):
            raise ValueError(f"bad eye-prior settings: {self}")


@dataclass(frozen=True)
class TransitConfig:
    """Guarded transit (``transit.py``): a click too uncertain to fly on, reached in hops to rests above
    retina points the network sees sharply a short way ahead of the tip."""

    step_px: float = 40.0  # a hop looks this far ahead of the tip's image toward the clicked pixel
    min_step_px: float = 10.0  # a hop refused is tried at half the step, never below this
    hover_mm: float = 1.0  # each hop rests this far above its retina point
    max_hops: int = 16  # hops tried before the click is refused; 0: refused before moving

    def __post_init__(self) -> None:
        ok = self.step_px >= self.min_step_px > 0 and self.hover_mm > 0
        if not (ok and self.max_hops >= 0):
            raise ValueError(f"bad transit settings: {self}")


@dataclass(frozen=True)
class FusionConfig:
    """How successive estimates of one goal become one (inverse variance, ``fusion.fuse``)."""

    fuse_window: int = 3  # the newest estimates fused
    spread_floor_mm: float = 0.02  # the weight floor: a zero spread (the oracle) does not dominate alone
    fuse_distance_spread: float = 0.5  # a spread is widened by this fraction of the estimate's distance |d|
    max_goal_shift_mm: float = 1.0  # a fused goal further than this from the first is perception drifting

    def __post_init__(self) -> None:
        ok = self.fuse_window >= 1 and self.spread_floor_mm >= 0 and self.fuse_distance_spread >= 0
        if not (ok and self.max_goal_shift_mm > 0):
            raise ValueError(f"bad fusion settings: {self}")


@dataclass(frozen=True)
class GuardConfig:
    """Checks that refuse or fault a task: stale or uncertain estimates, slow calls, tracking, the needle."""

    max_spread_mm: float = 0.5  # a prediction less certain than this is not acted on
    max_estimate_age_s: float = 0.25  # an estimate older than this (robot time) is never acted on
    max_compute_s: float = 1.0  # a perception or planning call in flight longer than this brakes the tool
    track_tolerance_mm: float = 0.15  # tip further than this from the plan …
    track_fault_s: float = 0.05  # … for longer than this is a tracking fault
    max_goal_off_retina_mm: float = 0.5  # a goal this far off the localized retina is refused
    tool_clear_px: float = 8.0  # a pixel this near the needle's shaft is refused (the retina is hidden)
    tip_free_mm: float = 0.6  # … counted from this far behind the tip (the tip may cover its goal)
    max_retract_mm: float = 5.0  # the longest back-out along the shaft in one retract
    min_insertion_mm: float = 3.0  # a retract leaves the tip at least this far past the port
    lift_mm: float = (
        1.0  # a navigate or localize begun with the tip at its landing backs it out this far first
    )

    def __post_init__(self) -> None:
        if not (self.max_spread_mm > 0 and self.max_estimate_age_s > 0 and self.max_compute_s > 0):
            raise ValueError(f"bad guard settings: {self}")
        if not (self.track_tolerance_mm > 0 and self.track_fault_s >= 0 and self.max_goal_off_retina_mm > 0):
            raise ValueError(f"bad guard settings: {self}")
        retracts = self.min_insertion_mm > 0 and self.max_retract_mm > 0 and self.lift_mm >= 0
        if not (retracts and self.tool_clear_px >= 0):
            raise ValueError(f"bad retract settings: {self}")


@dataclass(frozen=True)
class LocalizeConfig:
    """Localizing the eye: the one-frame grid, the survey flown when it is not enough, the sphere's fit."""

    grid: tuple[int, int] = (8, 6)  # one frame's pixels across the image (columns, rows)
    grid_margin: float = 0.12  # fraction of the image kept clear of the grid at each border
    radius_range_mm: tuple[float, float] = (8.0, 16.0)  # a fitted eye outside this is refused (adult eyes)
    ransac: RansacConfig = field(default_factory=RansacConfig)  # the sphere's and ellipsoid's robust fit
    survey_min_points: int = 24  # fewer certain points from one frame: survey
    survey_grid: tuple[int, int] = (9, 7)  # survey stations (columns, rows); (0, 0): one frame only
    survey_margin: float = 0.3  # the stations keep off the periphery, where the retina is steep
    survey_hover_mm: float = 1.0  # a station is flown to this far above its estimate
    survey_look_mm: float = 0.5  # … then looked at from this far above it
    survey_patch_px: float = 11.0  # the patch of pixels predicted round a station: its radius
    survey_patch_dirs: int = 12  # the patch: the station and this many pixels evenly round it
    survey_first_stages: int = 3  # stages allowed on the descent to the first station (never on hops)
    port_wall_mm: float = (
        0.75  # the port lies this far outside the retina: the adult wall's mean (0.5–1.0 mm)
    )
    # how well that distance is known: the wall's spread over eyes (σ 0.14 mm) with the port's registration
    # error (0.03 mm per axis); 0: the fit is not anchored at the port
    port_spread_mm: float = 0.15
    port_bend_mm: float = 0.1  # a port that would move the fitted retina more than this is not used

    def __post_init__(self) -> None:
        surveying = self.survey_min_points >= 1 and min(self.survey_grid) >= 0
        surveying = surveying and self.survey_hover_mm > 0 and self.survey_patch_px >= 0
        surveying = surveying and self.survey_first_stages >= 0 and self.survey_patch_dirs >= 0
        surveying = surveying and 0 < self.survey_look_mm <= self.survey_hover_mm
        if not (surveying and 0 <= self.survey_margin < 0.5 and 0 <= self.grid_margin < 0.5):
            raise ValueError(f"bad survey settings: {self}")
        if not (self.port_spread_mm >= 0 and self.port_bend_mm >= 0 and math.isfinite(self.port_wall_mm)):
            raise ValueError(f"bad port-anchor settings: {self}")


@dataclass(frozen=True)
class KnownConfig:
    """The running eye estimate: a sphere fitted to the retina points the tasks have seen sharply."""

    min_span_mm: float = 2.0  # the points must spread this far across the retina, both ways, to be fitted
    max_off_mm: float = 0.5  # on an eye not localized, a goal estimate this far off that sphere is refused

    def __post_init__(self) -> None:
        if not (self.min_span_mm >= 0 and self.max_off_mm > 0):
            raise ValueError(f"bad known-retina settings: {self}")


@dataclass(frozen=True)
class VesselConfig:
    """Following a vessel at hover height through the clicked waypoints."""

    vessel_speed_mm_s: float = 4.0  # nominal speed along the waypoints
    vessel_min_clearance_mm: float = 0.05  # the flight's clearance (at most half the hover height)
    hover_band_mm: float = 1.0  # the hover cost acts within this of the retina
    weights: VesselWeights = field(default_factory=lambda: VesselWeights(sclera=1e4))
    # long vessel horizons converge slowly at the last digits; 1e-5 of J keeps the hover error < 2 µm
    vessel_ddp: DDPConfig = field(default_factory=lambda: DDPConfig(max_iterations=300, tol_rel=1e-5))

    def __post_init__(self) -> None:
        if not (self.vessel_speed_mm_s > 0 and self.vessel_min_clearance_mm >= 0 and self.hover_band_mm > 0):
            raise ValueError(f"bad vessel settings: {self}")


@dataclass(frozen=True)
class EyeMotionConfig:
    """How clicked points follow a moving eye: riding on the sclera port, or tracked in the image."""

    # the clicked points and a flight's port move with the eye; None: aim at the pixels as clicked
    tracker: TrackerConfig | None = field(default_factory=TrackerConfig)
    navigate_port_motion: bool = True  # navigate's point rides on the port; False: tracked in the image
    vessel_port_motion: bool = True  # a vessel's waypoints ride on the port; False: tracked in the image
    fuse_max_shift_px: float = 0.5  # image-tracked: estimates from before the point moved further are stale

    def __post_init__(self) -> None:
        if not self.fuse_max_shift_px >= 0:
            raise ValueError(f"bad eye-motion settings: {self}")


@dataclass(frozen=True)
class TaskConfig:
    """Every task setting, by concern."""

    flight: FlightConfig = field(default_factory=FlightConfig)
    landing: LandingConfig = field(default_factory=LandingConfig)
    transit: TransitConfig = field(default_factory=TransitConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    guards: GuardConfig = field(default_factory=GuardConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    known: KnownConfig = field(default_factory=KnownConfig)
    vessel: VesselConfig = field(default_factory=VesselConfig)
    eye_motion: EyeMotionConfig = field(default_factory=EyeMotionConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    shadow: ShadowConfig = field(default_factory=ShadowConfig)

    def __post_init__(self) -> None:
        if not self.landing.land_spread_mm <= self.guards.max_spread_mm:
            raise ValueError(f"land_spread_mm must be at most max_spread_mm: {self}")
