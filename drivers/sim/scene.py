"""A physical simulation of the paper's rig: frame, floor, room, targets and two VL53L7CX.

This is where accuracy claims are won or lost, so every modelling choice is written down here
with the fact behind it. Facts come from ST's VL53L7CX ULD page (STSW-IMG036: "90° diagonal
FoV", "60° x 60° square FoV", 8x8 zones, 60 Hz, "up to 350 cm") and from
``vl53l7cx-protocol.md`` (status codes and ST's "~60 cm" merged-pulse description in section
7, fixed-point output scalings in section 6, the axial distance in section 8). ST's detailed
accuracy and ambient tables were not available to us, so every other number is marked
"assumption": an engineering choice picked to be plausible and kept in one named constant
so it can be revisited against a real sensor.

Scene (contracts.md frame: mm, origin at sensor ``left``'s optical centre, +x toward
``right``, +y into the frame toward its open side, +z up)
------------------------------------------------------------------------------------------
* Sensors: the poses of :meth:`tracking.geometry.Rig.paper` (``left`` at the origin, yaw 45°;
  ``right`` at (baseline, 0), yaw 135°), any pitch/roll honoured through
  :meth:`SensorPose.rotation`.
* The frame (paper: "a 1m x 1m square, with one side missing", "1-meter lengths of wood",
  sensors in brackets "in adjacent corners"): three boards 1000 mm long, 19 mm thick and
  140 mm tall (a 1x6 plank on edge: assumption). The back board runs
  along x behind the sensors; the two side boards butt inside its ends and run toward +y; the
  +y side is open. The paper's program used a 940 mm baseline, so the optical centres sit
  11 mm inside each side board's inner face (1000 - 2 x 19 = 962 mm between the side boards,
  (962 - 940) / 2 = 11 mm) and 25 mm in front of the back board (bracket depth: assumption).
  Boards: x from -30 to 970 mm, side-board inner faces at x = -11 and x = 951, back-board
  face at y = -25, open side at y = 975 (with the default 940 mm baseline).
* Mount height: the optical centres are 500 mm above the floor (``mount_height_mm``) and the
  boards are fixed with their top edge 20 mm above the optical centres (the paper does not
  say how its frame stands: assumption). The height is chosen from the paper's own evidence:
  its program takes the minimum of the anti-diagonal 4x4 zones, which include the bottom-
  right zone (3, 0); it could only have worked if no floor return in that zone was nearer
  than the far target positions (about 900 mm), which needs the floor at least ~440 mm
  below the sensors (the nearest floor point of zone (3, 0) is about 2.05 x the height
  away). The floor (reflectance 0.15, a matte grey floor at 940 nm: assumption) still shows
  in the bottom rows from about 1 m on; ``mount_height_mm=120`` models a frame lying on a
  table instead, where the floor fills the bottom rows at 250-300 mm.
* Room (``room=True``): a wall beyond the open side at y = ``physics.far_wall_mm``, side
  walls ``physics.side_wall_margin_mm`` outside the sensors (2500 and 1500 mm before the
  fit), ceiling 2400 mm above the floor, reflectance 0.5 (painted plaster: assumption).
  ``room=False`` leaves only the frame and the floor.
* Targets (:mod:`drivers.sim.targets`): vertical cylinders standing on the floor, 1500 mm
  tall so they fill the vertical field of view near the frame like the paper's
  fabric-covered tripod with a 10 cm foam cylinder (radius 50 mm, reflectance 0.5 for
  fabric at 940 nm: assumption). A person is a cylinder of radius 150 mm, reflectance 0.4,
  or (shape ``person``) two legs below a torso. A target's returns carry its range excess
  (light scattered below the foam's or fabric's surface). Motion comes from
  :mod:`drivers.sim.motion`.

Sensor model
------------
* Field of view and zones come from :mod:`tracking.geometry` only (60° x 60°, square, the
  90° diagonal; zone order and mirroring as documented there).
* Each zone is sampled by ``per_axis**2`` sub-rays spread over its solid angle
  (:func:`tracking.geometry.subray_angles_deg`): 20 x 20 at 4x4 and 10 x 10 at 8x8, both
  0.75° apart (``SUBRAYS_PER_AXIS``). A real chip integrates its cone continuously; a
  sampled cone makes a zone's mean range step whenever a sub-ray column crosses a
  cylinder's edge. Against 64 x 64 (4x4) and 32 x 32 (8x8), with the 100 mm target on the tracking
  tests' 56-spot grid inside the frame, 95 % of the status-5 zone distances under 1.2 m
  agree within 1 mm at 0.75° (the output's integer resolution), 2 mm at 1.25°, and
  3 mm / 11 mm at the earlier 4 x 4 (1.875°) / 6 x 6 (2.5°), where the coarse sampling
  also changes which surfaces merge into one peak. 0.75° is fine enough that the tracking's
  2 mm noise-free test measures the estimator, not the sampling; it costs about 0.6 ms
  per :meth:`Scene.measure` call (``tof-tracker bench --only sim``; 0.3 ms at
  the earlier spacing). A 100 mm cylinder at 2 m (2.9° wide) is never missed.
* A sub-ray hit carries radial range r, reflectance rho and incidence cosine; its signal is
  ``SIGNAL_REF_KCPS * (rho / 0.88) * cos(inc) * (1000 / r)**2 / n_subrays`` kcps/SPAD: a
  Lambertian surface filling the zone returns signal proportional to rho cos / r^2.
  ``SIGNAL_REF_KCPS`` (20 kcps/SPAD for ST's 88 % white target at 1 m) is an assumption of
  the order of magnitude the ULD reports for such a target.
* Histogram peaks: sub-ray returns sorted by range; a gap larger than ``PULSE_MERGE_MM``
  (150 mm: the range spread of a ~1 ns laser pulse: assumption) starts a new peak. A peak's
  range is the signal-weighted mean of its sub-ray ranges and its signal the sum. The zone
  reports ONE peak, chosen by ``target_order`` (``strongest``, the ULD default, or
  ``closest``) among the detected peaks; it never averages two peaks.
* Detection: photon counts ``N_s = signal * COUNTS_PER_KCPS[res]`` and
  ``N_b = ambient * COUNTS_PER_KCPS[res]``; ``SNR = N_s / sqrt(N_s + N_b)``. A peak is
  detected when SNR >= ``SNR_DETECT`` (3) and fully valid when SNR >= ``SNR_VALID`` (5).
  The counts constant is calibrated to ST's headline range: an 88 % target filling a 4x4
  zone in the dark is valid to 3.49 m ("up to 350 cm"). 8x8 zones get half the counts (a
  quarter of the SPADs, partly recovered by the longer frame: assumption) and so reach
  2.56 m. Ambient light raises ``N_b``, so the limit moves in (see the table below).
  :meth:`Scene.max_range_mm` computes these limits.
* Range noise: ``sigma_r = sqrt(SIGMA_FLOOR_MM**2 + (PULSE_SIGMA_MM / SNR)**2)`` (the centroid
  of a pulse of rms width 64 mm = 150 mm FWHM / 2.355, located with N_s signal photons
  against N_b background: shot-noise limited timing). It grows with distance (SNR falls as
  1/r in the dark, faster under ambient) and with ambient light. The reported
  ``range_sigma_mm`` is exactly the Gaussian sigma applied to ``distance_mm``.
* Reported distance (the physics' ``distance_model``, or the scene's own): ``axial`` (ST:
  the distance is "the adjacent side", along the
  optical axis, and a flat wall square to the sensor reads the same in every zone) is the
  peak's radial range times the zone's cosine factor: the cosine of the angle between the
  zone's centre ray and the axis, refined to ``sum(cos^3) / sum(cos^2)`` over the zone's
  sub-rays so that such a wall reads exactly its distance (the plain centre cosine would
  read it up to 0.5 % long at 4x4, a Jensen bias of averaging 1/cos over the zone; with one
  sub-ray per zone the two are identical). ``radial`` reports the range itself;
  ``axial-l5cx`` converts with the zone angles of the L5CX's 45 degree optics instead of
  the real ones. Rounded to whole mm and clipped at 0 like the ULD's integer output.
* Status codes (ULD user manual, vl53l7cx-protocol.md section 7): 5 valid; 9 when another
  detected peak lies within ``TARGET_SEPARATION_MM`` (600 mm: ST describes status 9 as "two
  targets within ~60 cm in one zone"; the reported distance is the chosen peak's own);
  3 (sigma check fail) for a peak detected with SNR between 3 and 5; 255 with
  ``nb_target_detected`` 0 when nothing is detected. Status 6 (first frame after start) is
  the emulator's business, not modelled here.
* ``signal_per_spad`` (kcps/SPAD) and ``ambient_per_spad`` are the chosen peak's signal and
  the zone's ambient rate, each with Poisson noise on its counts. Outputs are quantised
  like the ULD's fixed-point fields (sigma in 1/128 mm, rates in 1/2048 kcps/SPAD,
  reflectance in 0.5 %); the applied noise is Gaussian with the unquantised sigma, which
  differs from the reported one by at most 1/256 mm. ``reflectance`` (%) is what
  the chip infers, not the truth: ``88 * signal / SIGNAL_REF_KCPS * (r / 1000)**2``, i.e. it
  assumes the target fills the zone at normal incidence.
* Ambient: ``DARK_COUNT_KCPS`` (0.3 kcps/SPAD) plus the lighting preset's rate scaled by the
  mean reflectance the zone sees (divided by 0.5; no-hit rays count as 0.5). Presets, as
  rates at reflectance 0.5 (``physics.ambient_kcps``): ``dark`` 0, ``room`` 3, ``sunlight``
  200 kcps/SPAD in the ``ideal`` physics (assumptions, chosen so range visibly shrinks
  under ambient light as ST and the paper both report); the ``fitted`` physics has room
  light at 0.5 (the paper's room was dim at 940 nm, ``docs/validation.md``), which moves the
  room row below to 3.05 / 2.33 / 2.41 / 1.82 m. Resulting valid-range limits for a target
  filling a zone at normal incidence (``ideal``):

  ==========  ============  ============  ============  ============
  lighting    88 %, 4x4     88 %, 8x8     50 %, 4x4     50 %, 8x8
  ==========  ============  ============  ============  ============
  dark        3.49 m        2.56 m        2.63 m        1.93 m
  room        2.37 m        1.90 m        1.96 m        1.55 m
  sunlight    0.94 m        0.78 m        0.81 m        0.67 m
  ==========  ============  ============  ============  ============
* Failures (``failures=True``): each zone is dropped (status 255, 0 targets) with
  probability ``DROP_PROBABILITY[lighting]`` and replaced by an outlier (status 5, distance
  uniform in 50-3000 mm, the reported sigma unchanged since the chip does not know) with
  probability ``OUTLIER_PROBABILITY[lighting]``. Both rates are assumptions.
* Free physics (:mod:`drivers.sim.physics`, ``physics``): the distance convention, the
  field of view, the target's range excess, the noise over the reported sigma and the
  ambient rates and bias are a :class:`~drivers.sim.physics.Physics`, by default the values
  fitted to the paper's tables (``docs/validation.md``); ``physics="ideal"`` is the model
  before the fit.
* Rig errors (``sensor_errors``, off by default; ``--rig imperfect|random`` on the command
  line, :mod:`drivers.sim.rigs`): a :class:`SensorError` per sensor shifts and turns the
  real pose away from the nominal one in the header (upside down, a mirrored zone order),
  adds a range offset and scale and a fixed per-zone bias, changes the field of view and
  scales the noise above the reported sigma, as an uncalibrated, hand-mounted rig would.
  Without them the tracking knows the geometry exactly, which flatters it.
* Not modelled: the emitter's uneven illumination across the field of view, multipath,
  cover-glass crosstalk, temperature drift, wrap-around beyond the ambiguity range, motion
  blur within a frame, and the sensors seeing each other's bodies.
* Determinism: each frame's generator is seeded with (seed, sensor index, resolution,
  frame time in microseconds), so the same seed gives the same frames in any call order.
  ``noise=False`` gives exact, noise-free frames (no noise, drops or outliers).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from drivers.sim.motion import Still
from drivers.sim.physics import (
    L5CX_FOV_DEG,
    SIM_DISTANCE_MODELS,
    Physics,
    SimDistanceModel,
    physics_preset,
)
from drivers.sim.raycast import (
    Box,
    Cylinder,
    Hits,
    Plane,
    RayBundle,
    cast_boxes,
    cast_cylinders,
    cast_planes,
)
from drivers.sim.targets import (
    PERSON_RADIUS_MM,
    PERSON_REFLECTANCE,
    TARGET_HEIGHT_MM,
    TARGET_REFLECTANCE,
    SimTarget,
)
from tracking.frames import TargetStatus, ZoneFrame
from tracking.geometry import (
    FOV_DEG,
    Rig,
    SensorPose,
    grid_size,
    local_axial_rays,
    subray_angles_deg,
)

FloatArray = NDArray[np.float64]
Lighting = Literal["dark", "room", "sunlight"]
TargetOrder = Literal["strongest", "closest"]

LIGHTINGS: tuple[Lighting, ...] = ("dark", "room", "sunlight")
TARGET_ORDERS: tuple[TargetOrder, ...] = ("strongest", "closest")

# --- sensor model constants (see the module docstring for the reasoning) -----------------
SIGNAL_REF_KCPS = 20.0
"""kcps/SPAD from an 88 % target filling a zone at 1 m, normal incidence (assumption)."""
REF_REFLECTANCE = 0.88
COUNTS_PER_KCPS = {16: 18.0, 64: 9.0}
"""Effective detected counts per frame per kcps/SPAD of a zone (calibrated to 3.5 m)."""
SNR_DETECT = 3.0
SNR_VALID = 5.0
PULSE_MERGE_MM = 150.0
TARGET_SEPARATION_MM = 600.0
PULSE_SIGMA_MM = 64.0
SIGMA_FLOOR_MM = 1.5
DARK_COUNT_KCPS = 0.3
AMBIENT_KCPS: dict[str, float] = {"dark": 0.0, "room": 3.0, "sunlight": 200.0}
"""The ambient rates before the fit (:data:`drivers.sim.physics.IDEAL`); a scene takes its
rates from its :class:`~drivers.sim.physics.Physics`."""
DROP_PROBABILITY: dict[str, float] = {"dark": 0.002, "room": 0.005, "sunlight": 0.02}
OUTLIER_PROBABILITY: dict[str, float] = {"dark": 0.0005, "room": 0.002, "sunlight": 0.01}
OUTLIER_RANGE_MM = (50.0, 3000.0)
SUBRAYS_PER_AXIS = {16: 20, 64: 10}

# --- scene constants ----------------------------------------------------------------------
BOARD_LENGTH_MM = 1000.0
BOARD_THICKNESS_MM = 19.0
BOARD_HEIGHT_MM = 140.0
BOARD_REFLECTANCE = 0.45
BRACKET_DEPTH_MM = 25.0
MOUNT_HEIGHT_MM = 500.0
BOARD_TOP_ABOVE_SENSOR_MM = 20.0
FLOOR_REFLECTANCE = 0.15
ROOM_REFLECTANCE = 0.5
ROOM_HEIGHT_MM = 2400.0
__all__ = ["PERSON_RADIUS_MM", "PERSON_REFLECTANCE", "TARGET_HEIGHT_MM", "TARGET_REFLECTANCE",
           "Scene", "SensorError", "SimTarget"]


@dataclass(frozen=True)
class SensorError:
    """How a simulated sensor differs from its nominal pose and range (what the header says).

    The rays are cast from the perturbed pose and the reported distance is
    ``distance * range_scale + range_offset_mm`` (+ the zone's fixed bias) before noise, so
    a recording made with errors carries its nominal rig in the header and gives
    ``tof-tracker calibrate`` something real to find. Beyond the pose and range:

    * ``roll_deg`` 180 is a sensor mounted upside down; +-45 a bracket that turns one of the
      zone grid's diagonals level.
    * ``mirrored``: the zone grid's columns are reversed against the nominal order (a module
      seen through the other side, or a zone order the driver has wrong); a nominal pose
      that says ``mirrored`` is rendered mirrored, and this error undoes it.
    * ``fov_deg``: the field of view this module really splits into zones (None: the scene's
      physics, 60 by default).
    * ``zone_bias_mm``: the spread (1 sigma) of a fixed per-zone range bias, drawn once per
      resolution from ``zone_bias_seed`` (a module's uneven offset calibration).
    * ``noise_scale``: the applied range noise over the reported ``range_sigma_mm``, on top
      of the physics' own scale (a chip more optimistic about itself than it should be).
    """

    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    x_mm: float = 0.0
    y_mm: float = 0.0
    range_offset_mm: float = 0.0
    range_scale: float = 1.0
    z_mm: float = 0.0
    mirrored: bool = False
    fov_deg: float | None = None
    zone_bias_mm: float = 0.0
    zone_bias_seed: int = 0
    noise_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.fov_deg is not None and not 20.0 <= self.fov_deg <= 90.0:
            raise ValueError(f"fov_deg must be between 20 and 90, got {self.fov_deg}")
        if self.zone_bias_mm < 0 or not self.noise_scale > 0 or not self.range_scale > 0:
            raise ValueError("zone_bias_mm must be >= 0, noise_scale and range_scale > 0; got "
                             f"{self.zone_bias_mm}, {self.noise_scale}, {self.range_scale}")

    def apply(self, pose: SensorPose) -> SensorPose:
        """The sensor's real pose given its nominal one."""
        return dataclasses.replace(
            pose, x_mm=pose.x_mm + self.x_mm, y_mm=pose.y_mm + self.y_mm,
            z_mm=pose.z_mm + self.z_mm,
            yaw_deg=pose.yaw_deg + self.yaw_deg, pitch_deg=pose.pitch_deg + self.pitch_deg,
            roll_deg=pose.roll_deg + self.roll_deg)

    def zone_bias(self, resolution: int) -> FloatArray:
        """The fixed per-zone range bias (mm) at this resolution, chip order."""
        if self.zone_bias_mm == 0:
            return np.zeros(resolution)
        rng = np.random.default_rng([self.zone_bias_seed, resolution, 0xB1A5])
        return self.zone_bias_mm * rng.standard_normal(resolution)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for a recording's ``meta``: provenance, never read by the tracking)."""
        out: dict[str, Any] = {}
        for k, v in dataclasses.asdict(self).items():
            out[k] = v if isinstance(v, bool | int) or v is None else round(float(v), 4)
        return out

    @classmethod
    def random(cls, rng: np.random.Generator) -> SensorError:
        """Plausible mounting and ranging errors of a hand-built rig (all assumptions):
        yaw sigma 1.5 deg and pitch sigma 1 deg (3D-printed bracket, hand-fitted), position
        sigma 3 mm, range offset sigma 8 mm and scale sigma 0.5 % (uncalibrated module)."""
        return cls(yaw_deg=float(rng.normal(0.0, 1.5)), pitch_deg=float(rng.normal(0.0, 1.0)),
                   x_mm=float(rng.normal(0.0, 3.0)), y_mm=float(rng.normal(0.0, 3.0)),
                   range_offset_mm=float(rng.normal(0.0, 8.0)),
                   range_scale=float(1.0 + rng.normal(0.0, 0.005)))


@dataclass(frozen=True)
class _ZoneGeometry:
    """Per (sensor, resolution): sub-ray directions and the static scene's hits (cached)."""

    rays: RayBundle  # Z * S unit sub-rays from the optical centre, world frame
    static: Hits
    factor: FloatArray  # (Z,) radial range -> reported distance, per the convention
    n_subrays: int
    weights: FloatArray  # (S,) each sub-ray's share of its zone's response (sum 1)
    zone_bias: FloatArray  # (Z,) fixed per-zone range bias (mm)
    noise_scale: float  # applied noise over reported sigma
    static_peaks: dict[str, _Peaks] = field(default_factory=dict)  # per target order


def _blurred_subrays(resolution: int, per_axis: int, blur_deg: float
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sub-ray azimuths and elevations (Z, S) and their weights (S,) for zones whose edges
    are blurred by a Gaussian of ``blur_deg`` (the receiver optics' point spread).

    Without blur: ``per_axis**2`` sub-rays tiling each zone, equal weights. With blur the
    grid of the same spacing extends ``2 * blur_deg`` beyond each edge, and a sub-ray at
    offset ``(a, e)`` from the zone centre weighs ``p(a) p(e)``, ``p(a)`` the chance that a
    ray at ``a`` lands inside the zone's ``[-h, h]`` after the blur:
    ``Phi((a + h) / blur) - Phi((a - h) / blur)``. Weights sum to 1 per zone, so a uniform
    scene still returns the same total signal; neighbouring zones now share sub-rays.
    """
    az, el = subray_angles_deg(resolution, per_axis)
    s_count = per_axis * per_axis
    if blur_deg <= 0:
        return az, el, np.full(s_count, 1.0 / s_count)
    pitch = FOV_DEG / grid_size(resolution)
    spacing = pitch / per_axis
    margin = math.ceil(2.0 * blur_deg / spacing)
    offsets = (np.arange(-margin, per_axis + margin) + 0.5) * spacing - pitch / 2.0
    half = pitch / 2.0
    erf = np.vectorize(math.erf)
    inside = 0.5 * (erf((offsets + half) / (blur_deg * math.sqrt(2.0)))
                    - erf((offsets - half) / (blur_deg * math.sqrt(2.0))))
    d_az, d_el = np.meshgrid(offsets, offsets, indexing="xy")
    w_az, w_el = np.meshgrid(inside, inside, indexing="xy")
    weights = (w_az * w_el).ravel()
    centre_az, centre_el = az.mean(axis=1), el.mean(axis=1)
    return (centre_az[:, None] + d_az.ravel()[None, :],
            centre_el[:, None] + d_el.ravel()[None, :], weights / weights.sum())


def _unit(rays: FloatArray) -> FloatArray:
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def frame_boxes(baseline_mm: float, mount_height_mm: float) -> list[Box]:
    """The paper's three boards as boxes (see the module docstring for the layout)."""
    x_left, y_back, x_right, y_far = frame_interior_mm(baseline_mm)  # inner faces
    z_hi = BOARD_TOP_ABOVE_SENSOR_MM
    z_lo = max(z_hi - BOARD_HEIGHT_MM, -mount_height_mm)  # never below the floor
    t = BOARD_THICKNESS_MM
    return [
        Box((x_left - t, y_back - t, z_lo), (x_right + t, y_back, z_hi), BOARD_REFLECTANCE,
            "back board"),
        Box((x_left - t, y_back, z_lo), (x_left, y_far, z_hi), BOARD_REFLECTANCE,
            "left board"),
        Box((x_right, y_back, z_lo), (x_right + t, y_far, z_hi), BOARD_REFLECTANCE,
            "right board"),
    ]


def frame_interior_mm(baseline_mm: float = 940.0) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the space inside the frame's boards, open side at y1."""
    # optical centre to the side board's inner face
    side_clear = (BOARD_LENGTH_MM - 2 * BOARD_THICKNESS_MM - baseline_mm) / 2.0
    return (-side_clear, -BRACKET_DEPTH_MM, baseline_mm + side_clear,
            -BRACKET_DEPTH_MM + BOARD_LENGTH_MM)


@dataclass
class Scene:
    """Static surfaces, moving cylinders and sensor poses; :meth:`measure` renders frames.

    Treat a scene as fixed once it has measured: the static surfaces' hits and histogram
    peaks are cached per sensor and resolution (only targets move). Build a new scene to
    change the lighting, surfaces or poses.
    """

    rig: Rig
    planes: list[Plane]
    boxes: list[Box]
    targets: list[SimTarget]
    lighting: Lighting = "dark"
    seed: int = 0
    noise: bool = True
    failures: bool = True
    mount_height_mm: float = MOUNT_HEIGHT_MM
    distance_model: SimDistanceModel | None = None
    """The chip's distance convention; None takes the physics' (``physics.distance_model``)."""
    subrays_per_axis: dict[int, int] = field(default_factory=lambda: dict(SUBRAYS_PER_AXIS))
    sensor_errors: dict[str, SensorError] = field(default_factory=dict)
    physics: Physics = field(default_factory=lambda: physics_preset(None))
    """The free physics (:mod:`drivers.sim.physics`); the default is the ``fitted`` preset."""
    _cache: dict[tuple[str, int], _ZoneGeometry] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.physics, str):  # a preset name is accepted as a convenience
            self.physics = physics_preset(self.physics)
        unknown = set(self.sensor_errors) - set(self.sensor_ids)
        if unknown:
            raise ValueError(f"sensor_errors for unknown sensors {sorted(unknown)}; "
                             f"known: {list(self.sensor_ids)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.lighting not in LIGHTINGS:
            raise ValueError(f"lighting must be one of {', '.join(LIGHTINGS)}, "
                             f"got {self.lighting!r}")
        if self.convention not in SIM_DISTANCE_MODELS:
            raise ValueError(f"distance_model must be one of {', '.join(SIM_DISTANCE_MODELS)}, "
                             f"got {self.distance_model!r}")

    @classmethod
    def paper_rig(
        cls,
        target_xy_mm: tuple[float, float] | None = None,
        lighting: Lighting = "dark",
        seed: int = 0,
        baseline_mm: float = 940.0,
        noise: bool = True,
        *,
        targets: Sequence[SimTarget] | None = None,
        target_radius_mm: float = 50.0,
        room: bool = True,
        failures: bool = True,
        mount_height_mm: float = MOUNT_HEIGHT_MM,
        distance_model: SimDistanceModel | None = None,
        sensor_errors: dict[str, SensorError] | None = None,
        physics: Physics | str | None = None,
        rolls_deg: tuple[float, float] = (0.0, 0.0),
    ) -> Scene:
        """The paper's frame, floor (and room) with an optional static cylinder target.

        ``targets`` replaces the static target with moving ones (see :mod:`drivers.sim.motion`).
        ``physics`` is a preset name or a :class:`Physics` (default ``fitted``);
        ``distance_model`` overrides its distance convention. ``rolls_deg`` are the sensors'
        nominal rolls (part of the rig, so of a recording's header: the paper's brackets,
        see :mod:`drivers.sim.scenarios`); ``sensor_errors`` are what the header is not told.
        The nominal rig keeps the configuration's ``axial`` distance model whatever the
        physics.
        """
        world = physics_preset(physics)
        base = Rig.paper(baseline_mm=baseline_mm, target_radius_mm=target_radius_mm)
        rig = dataclasses.replace(base, sensors=tuple(
            dataclasses.replace(pose, roll_deg=float(roll))
            for pose, roll in zip(base.sensors, rolls_deg, strict=True)))
        floor_z = -mount_height_mm
        planes = [Plane((0.0, 0.0, 1.0), floor_z, FLOOR_REFLECTANCE, "floor")]
        if room:
            planes += [
                Plane((0.0, 1.0, 0.0), world.far_wall_mm, ROOM_REFLECTANCE, "far wall"),
                Plane((1.0, 0.0, 0.0), -world.side_wall_margin_mm, ROOM_REFLECTANCE,
                      "left wall"),
                Plane((1.0, 0.0, 0.0), baseline_mm + world.side_wall_margin_mm, ROOM_REFLECTANCE,
                      "right wall"),
                Plane((0.0, 0.0, 1.0), floor_z + ROOM_HEIGHT_MM, ROOM_REFLECTANCE, "ceiling"),
            ]
        if targets is None:
            targets = [] if target_xy_mm is None else [
                SimTarget(Still(float(target_xy_mm[0]), float(target_xy_mm[1]), "static"),
                          radius_mm=target_radius_mm)]
        return cls(rig=rig, planes=planes, boxes=frame_boxes(baseline_mm, mount_height_mm),
                   targets=list(targets), lighting=lighting, seed=seed, noise=noise,
                   failures=failures, mount_height_mm=mount_height_mm,
                   distance_model=distance_model, sensor_errors=dict(sensor_errors or {}),
                   physics=world)

    @property
    def convention(self) -> SimDistanceModel:
        """The distance convention the simulated chips use (this scene's or its physics')."""
        return self.distance_model or self.physics.distance_model

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.rig.sensors)

    def true_pose(self, sensor_id: str) -> SensorPose:
        """Where the sensor really is: its nominal pose plus its :class:`SensorError`."""
        pose = self.rig.sensor(sensor_id)
        error = self.sensor_errors.get(sensor_id)
        return pose if error is None else error.apply(pose)

    def truth(self, t_s: float) -> tuple[str, float, float] | None:
        """The first target's labelled position at ``t_s``, or None (absent or unlabelled)."""
        if not self.targets:
            return None
        where = self.targets[0].trajectory.at(t_s)
        if where is None or where[0] is None:
            return None
        return (where[0], where[1], where[2])

    def cylinders(self, t_s: float) -> list[Cylinder]:
        """The targets present at ``t_s`` as cylinders standing on the floor (a person is
        three: two legs and a torso)."""
        floor = -self.mount_height_mm
        excess = self.physics.target_excess_mm
        return [c for target in self.targets for c in target.cylinders(t_s, floor, excess)]

    def _geometry(self, sensor_id: str, resolution: int) -> _ZoneGeometry:
        key = (sensor_id, resolution)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        pose = self.true_pose(sensor_id)
        error = self.sensor_errors.get(sensor_id) or SensorError()
        per_axis = self.subrays_per_axis[resolution]
        az0, el0, weights = _blurred_subrays(resolution, per_axis, self.physics.zone_blur_deg)
        fov = self.physics.fov_deg if error.fov_deg is None else error.fov_deg
        # Zones split the field of view uniformly, so another FoV scales every angle.
        az, el = az0 * (fov / FOV_DEG), el0 * (fov / FOV_DEG)
        if error.mirrored != pose.mirrored:  # a mirrored nominal pose, or a hidden mirror
            az = -az
        local = _unit(local_axial_rays(az, el))
        dirs = (local @ pose.rotation().T).reshape(-1, 3)
        origin = pose.position_mm
        static = cast_planes(origin, dirs, self.planes).nearest(
            cast_boxes(origin, dirs, self.boxes))
        # Radial -> axial factor per zone: the zone-centre cosine, refined so that a flat
        # wall square to the axis reads flat (ST's documented behaviour). On such a wall a
        # sub-ray at angle g has r = D / cos g and signal ~ cos g * cos^2 g / D^2, so the
        # peak's weighted mean range is D * sum(cos^2) / sum(cos^3); the factor inverts it.
        # With one sub-ray per zone it is exactly the zone-centre cosine.
        # ``axial-l5cx`` converts with the angles the L5CX's optics would give these zones.
        convention = self.convention
        if convention == "radial":
            factor = np.ones(resolution)
        else:
            angles = local if convention == "axial" else _unit(local_axial_rays(
                az0 * (L5CX_FOV_DEG / FOV_DEG), el0 * (L5CX_FOV_DEG / FOV_DEG)))
            cos_g = angles[..., 0]  # forward part of the unit sub-ray = cos(angle to axis)
            factor = np.sum(weights * cos_g**3, axis=1) / np.sum(weights * cos_g**2, axis=1)
        geo = _ZoneGeometry(RayBundle.of(origin, dirs), static, factor, weights.size, weights,
                            error.zone_bias(resolution),
                            error.noise_scale * self.physics.noise_scale)
        self._cache[key] = geo
        return geo

    def _rng(self, sensor_id: str, resolution: int, t_s: float) -> np.random.Generator:
        index = self.sensor_ids.index(sensor_id)
        t_us = round(t_s * 1e6)  # SeedSequence takes non-negative integers only
        return np.random.default_rng([self.seed, index, resolution, abs(t_us), int(t_us < 0)])

    def measure(self, sensor_id: str, resolution: int, t_s: float, *,
                target_order: TargetOrder = "strongest", seq: int = 0) -> ZoneFrame:
        """The chip's per-zone outputs for one frame of ``sensor_id`` at time ``t_s``."""
        grid_size(resolution)
        if target_order not in TARGET_ORDERS:
            raise ValueError(f"target_order must be 'strongest' or 'closest', "
                             f"got {target_order!r}")
        geo = self._geometry(sensor_id, resolution)
        peaks = geo.static_peaks.get(target_order)
        if peaks is None:  # the static scene's peaks never change: computed once
            peaks = _peaks(geo.static, geo.weights, resolution, self.ambient_kcps,
                           target_order, self.physics.detect_snr)
            geo.static_peaks[target_order] = peaks
        cylinders = self.cylinders(t_s)
        if cylinders:
            # Only zones where a target is nearer than the static scene need new peaks.
            moving = cast_cylinders(geo.rays, cylinders)
            nearer = moving.range_mm < geo.static.range_mm
            zones = np.asarray(nearer.reshape(resolution, geo.n_subrays).any(axis=1))
            if zones.any():
                rays = np.repeat(zones, geo.n_subrays)
                sub = geo.static.subset(rays).nearest(moving.subset(rays))
                peaks = peaks.overlay(zones, _peaks(sub, geo.weights, resolution,
                                                    self.ambient_kcps, target_order,
                                                    self.physics.detect_snr))
        return _render(self, geo, peaks, sensor_id, resolution, t_s, seq)

    @property
    def ambient_kcps(self) -> float:
        """This scene's ambient rate at reflectance 0.5 (kcps/SPAD), from its physics."""
        return float(self.physics.ambient_kcps[self.lighting])

    def max_range_mm(self, resolution: int, reflectance: float = REF_REFLECTANCE) -> float:
        """Radial range to which a target filling a zone at normal incidence is still valid.

        Solves ``N_s / sqrt(N_s + N_b) = SNR_VALID`` for the signal; used by docs and tests
        to state the model's range limits per lighting preset.
        """
        counts = COUNTS_PER_KCPS[resolution]
        n_b = (DARK_COUNT_KCPS + self.ambient_kcps * reflectance / 0.5) * counts
        k = SNR_VALID**2
        n_s = (k + math.sqrt(k * k + 4 * k * n_b)) / 2.0
        signal = n_s / counts
        return 1000.0 * math.sqrt(SIGNAL_REF_KCPS * (reflectance / REF_REFLECTANCE) / signal)


class _Peaks(NamedTuple):
    """Noise-free per-zone result of the histogram stage, arrays of shape (zones,)."""

    range_mm: NDArray[Any]  # chosen peak's radial range (0 where nothing is detected)
    signal_kcps: NDArray[Any]  # chosen peak's signal per SPAD
    snr: NDArray[Any]  # chosen peak's signal-to-noise ratio (1 where nothing is detected)
    detected: NDArray[Any]  # bool
    merged: NDArray[Any]  # bool: another detected peak within TARGET_SEPARATION_MM
    ambient_kcps: NDArray[Any]

    def overlay(self, rows: NDArray[Any], other: _Peaks) -> _Peaks:
        """These peaks with the zones in ``rows`` replaced by ``other`` (one per True)."""
        out = []
        for mine, theirs in zip(self, other, strict=True):
            arr = mine.copy()
            arr[rows] = theirs
            out.append(arr)
        return _Peaks(*out)


def _peaks(hits: Hits, weights: FloatArray, resolution: int, ambient_kcps: float,
           target_order: TargetOrder, detect_snr: float = SNR_DETECT) -> _Peaks:
    """Histogram peaks, detection and target choice for the zones whose sub-ray hits these
    are (``hits`` holds ``zones * s_count`` rays, zone-major; ``weights`` (S,) is each
    sub-ray's share of its zone's response)."""
    s_count = weights.size
    z_count = hits.range_mm.shape[0] // s_count
    rng_mm = hits.optical_range_mm.reshape(z_count, s_count)  # what the pulse's delay says
    found = np.isfinite(rng_mm)
    safe_r = np.where(found, hits.range_mm.reshape(z_count, s_count), 1.0)  # 1/r^2: geometric
    refl = hits.reflectance.reshape(z_count, s_count)
    sig = np.where(found, SIGNAL_REF_KCPS * (refl / REF_REFLECTANCE)
                   * hits.cos_incidence.reshape(z_count, s_count)
                   * (1000.0 / safe_r) ** 2 * weights, 0.0)
    seen_refl = np.where(found, refl, 0.5) @ weights
    ambient = DARK_COUNT_KCPS + ambient_kcps * seen_refl / 0.5  # (Z,)

    # Histogram peaks: sort returns by range, split where consecutive ranges differ by more
    # than the pulse-merge distance, then sum signal and signal*range per peak.
    order = np.argsort(rng_mm, axis=1)
    r_sorted = np.take_along_axis(rng_mm, order, axis=1)
    s_sorted = np.take_along_axis(sig, order, axis=1)
    hit_sorted = np.isfinite(r_sorted)
    with np.errstate(invalid="ignore"):
        gaps = np.diff(r_sorted, axis=1) > PULSE_MERGE_MM
    new_peak = np.concatenate([np.ones((z_count, 1), dtype=bool), gaps], axis=1)
    peak_id = np.cumsum(new_peak, axis=1) - 1
    flat = (np.arange(z_count)[:, None] * s_count + peak_id)[hit_sorted]
    weights = s_sorted[hit_sorted]
    peak_sig = np.bincount(flat, weights=weights, minlength=z_count * s_count)
    peak_sr = np.bincount(flat, weights=weights * r_sorted[hit_sorted],
                          minlength=z_count * s_count)
    peak_sig = peak_sig.reshape(z_count, s_count)
    has_peak = peak_sig > 0
    peak_r = np.where(has_peak, peak_sr.reshape(z_count, s_count) / np.where(has_peak, peak_sig,
                                                                             1.0), np.inf)

    counts = COUNTS_PER_KCPS[resolution]
    n_s = peak_sig * counts
    n_b = (ambient * counts)[:, None]
    snr = np.where(has_peak, n_s / np.sqrt(n_s + n_b + 1e-12), 0.0)
    detected = snr >= detect_snr
    if target_order == "strongest":
        choice = np.argmax(np.where(detected, peak_sig, -1.0), axis=1)
    else:
        choice = np.argmin(np.where(detected, peak_r, np.inf), axis=1)
    rows = np.arange(z_count)
    any_detected = np.asarray(detected.any(axis=1))
    r_chosen = np.where(any_detected, peak_r[rows, choice], 0.0)
    s_chosen = np.where(any_detected, peak_sig[rows, choice], 0.0)
    snr_chosen = np.where(any_detected, snr[rows, choice], 1.0)
    others = detected.copy()
    others[rows, choice] = False
    merged = (others & (np.abs(peak_r - r_chosen[:, None]) < TARGET_SEPARATION_MM)).any(axis=1)
    return _Peaks(r_chosen, s_chosen, snr_chosen, any_detected, merged, ambient)


def _render(scene: Scene, geo: _ZoneGeometry, peaks: _Peaks, sensor_id: str, resolution: int,
            t_s: float, seq: int) -> ZoneFrame:
    """Reported distance, noise, failures, status and quantisation for one frame."""
    z_count = resolution
    r_chosen, s_chosen, snr_chosen, any_detected, merged, ambient = peaks
    counts = COUNTS_PER_KCPS[resolution]
    factor = geo.factor
    error = scene.sensor_errors.get(sensor_id)
    scale, offset = (1.0, 0.0) if error is None else (error.range_scale, error.range_offset_mm)
    physics = scene.physics
    snr_timing = snr_chosen
    if physics.ambient_noise_gain != 1.0:  # lamp light only, not the SPADs' dark counts
        n_s, n_dark = s_chosen * counts, DARK_COUNT_KCPS * counts
        n_light = np.maximum(ambient - DARK_COUNT_KCPS, 0.0) * counts
        snr_timing = np.where(any_detected, n_s / np.sqrt(
            n_s + n_dark + physics.ambient_noise_gain * n_light + 1e-12), 1.0)
    sigma_mm = np.sqrt(SIGMA_FLOOR_MM**2 + (PULSE_SIGMA_MM / snr_timing) ** 2) * factor
    distance = (r_chosen * factor * scale * physics.range_scale + offset + geo.zone_bias
                + physics.sigma_bias * sigma_mm)
    status = np.where(snr_chosen >= SNR_VALID,
                      np.where(merged, TargetStatus.VALID_MERGED_PULSE, TargetStatus.VALID),
                      TargetStatus.SIGMA_FAIL).astype(np.uint8)
    nb: NDArray[np.uint8] = np.asarray(any_detected, dtype=np.uint8)
    signal_out = s_chosen.copy()
    ambient_out = ambient.copy()

    if scene.noise:
        rng = scene._rng(sensor_id, resolution, t_s)
        distance = distance + geo.noise_scale * sigma_mm * rng.standard_normal(z_count)
        signal_out = np.maximum(rng.normal(s_chosen * counts, np.sqrt(s_chosen * counts)), 0.0
                                ) / counts
        ambient_out = np.maximum(rng.normal(ambient * counts, np.sqrt(ambient * counts)), 0.0
                                 ) / counts
        if scene.failures:
            u_drop = rng.random(z_count)
            u_out = rng.random(z_count)
            ghost = rng.uniform(*OUTLIER_RANGE_MM, size=z_count)
            outlier = any_detected & (u_out < OUTLIER_PROBABILITY[scene.lighting])
            distance = np.where(outlier, ghost, distance)
            status = np.where(outlier, np.uint8(TargetStatus.VALID), status).astype(np.uint8)
            dropped = u_drop < DROP_PROBABILITY[scene.lighting]
            nb = np.asarray(np.where(dropped, 0, nb), dtype=np.uint8)

    none = nb == 0
    status = np.where(none, np.uint8(TargetStatus.NO_TARGET), status).astype(np.uint8)
    distance = np.where(none, 0.0, np.maximum(np.rint(distance), 0.0))
    reflectance = np.where(none, 0.0, 100.0 * REF_REFLECTANCE * signal_out / SIGNAL_REF_KCPS
                           * (r_chosen / 1000.0) ** 2)
    # Quantise like the ULD's fixed-point fields: sigma /128 mm, rates /2048 kcps, 0.5 %.
    return ZoneFrame(
        sensor_id=sensor_id, t_s=t_s, seq=seq, distance_mm=distance, target_status=status,
        nb_target_detected=nb,
        range_sigma_mm=np.rint(np.where(none, 0.0, sigma_mm) * 128.0) / 128.0,
        signal_per_spad=np.rint(np.where(none, 0.0, signal_out) * 2048.0) / 2048.0,
        ambient_per_spad=np.rint(ambient_out * 2048.0) / 2048.0,
        reflectance=np.rint(reflectance * 2.0) / 2.0,
    )

