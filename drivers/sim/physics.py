"""The simulator's free physics: what no datasheet fixes and the paper's tables constrain.

Everything else in :mod:`drivers.sim.scene` is a stated assumption of a plausible chip;
the values here are the ones the fit to the paper's real measurements (Tables 1 and 2,
``tof-tracker validate``, ``docs/validation.md``) speaks to. A :class:`Physics` is part of a
:class:`~drivers.sim.scene.Scene`, never of a recording's header: the header carries the
nominal rig a user would configure, and no estimator is told what the physics was.

Presets (:data:`PRESETS`):

* ``fitted`` (the default): the values the fit selected, see ``docs/validation.md`` for the
  residuals behind each one.
* ``ideal``: the simulator before the fit, the physics the ``best`` estimator's forward
  model assumes (axial distance, 60 degree field of view, no range excess, noise exactly
  the reported sigma). Tests that check an estimator's own arithmetic ask for it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

SimDistanceModel = Literal["axial", "radial", "axial-l5cx"]
"""How the chip turns a peak's radial range into ``distance_mm``.

``axial``: along the optical axis with the chip's own zone angles (ST's documented
behaviour); ``radial``: the range itself; ``axial-l5cx``: along the axis, but with the
zone angles of the VL53L5CX (45 degree square field of view), as firmware written for that
chip would convert on the VL53L7CX's wider optics (the paper's program uploaded the L5CX
firmware, ``vl53l7cx-protocol.md`` section 3).
"""
SIM_DISTANCE_MODELS: tuple[SimDistanceModel, ...] = ("axial", "radial", "axial-l5cx")
L5CX_FOV_DEG = 45.0
"""The VL53L5CX's square field of view (ST: 63 degrees diagonal)."""


@dataclass(frozen=True)
class Physics:
    """The free physics of one simulated world (module doc); all sensors share it."""

    name: str = "custom"
    distance_model: SimDistanceModel = "axial"
    fov_deg: float = 60.0
    """The square field of view the zones really split (the header's rig assumes 60)."""
    target_excess_mm: float = 0.0
    """Range read beyond a target's surface (foam/fabric sub-surface scattering)."""
    noise_scale: float = 1.0
    """Applied range noise over the chip's reported ``range_sigma_mm``."""
    ambient_kcps: Mapping[str, float] = field(default_factory=lambda: {
        "dark": 0.0, "room": 3.0, "sunlight": 200.0})
    """Ambient rate per lighting preset, kcps/SPAD at reflectance 0.5."""
    zone_blur_deg: float = 0.0
    """Gaussian blur (1 sigma, degrees) of every zone's edges: the receiver optics' point
    spread, which lets neighbouring zones share what lies near their common edge."""
    far_wall_mm: float = 2500.0
    """Where the room's wall beyond the frame's open side stands (y, mm): what the zones
    looking out of the frame see (the paper does not describe its room)."""
    side_wall_margin_mm: float = 1500.0
    """How far the room's side walls stand outside the sensors (x, mm)."""
    detect_snr: float = 3.0
    """Signal-to-noise ratio from which a zone reports a target at all (status 3 below 5,
    the chip's valid threshold): how weak a return the firmware still reports."""
    ambient_noise_gain: float = 1.0
    """How much more lamp light spoils the timing than its shot noise alone would: mains
    lamps flicker at twice the mains frequency, so the chip's ambient estimate and the
    histogram it subtracts it from see different light. The range sigma uses
    ``N_s / sqrt(N_s + N_dark + gain * N_light)``; detection and status keep the plain
    ratio, and the SPADs' dark counts are steady (gain 1)."""
    sigma_bias: float = 0.0
    """Weak returns read long: every reading is biased by this many times its zone's range
    sigma (a pulse with a scattering tail, located less well the fewer photons it has;
    ambient light raises the sigma, so the bias too)."""
    range_scale: float = 1.0
    """Every reading times this (a timing calibration that is not the chip's own)."""

    def __post_init__(self) -> None:
        if self.distance_model not in SIM_DISTANCE_MODELS:
            raise ValueError(f"distance_model must be one of {', '.join(SIM_DISTANCE_MODELS)},"
                             f" got {self.distance_model!r}")
        if not 20.0 <= self.fov_deg <= 90.0:
            raise ValueError(f"fov_deg must be between 20 and 90, got {self.fov_deg}")
        if not 1.0 <= self.detect_snr <= 5.0:
            raise ValueError(f"detect_snr must be between 1 and 5, got {self.detect_snr}")
        if not 1.0 <= self.ambient_noise_gain <= 1000.0:
            raise ValueError("ambient_noise_gain must be between 1 and 1000, got "
                             f"{self.ambient_noise_gain}")
        if not 0.0 <= self.zone_blur_deg <= 5.0:
            raise ValueError(f"zone_blur_deg must be between 0 and 5, got {self.zone_blur_deg}")
        if not self.noise_scale > 0 or not 0.8 <= self.range_scale <= 1.2:
            raise ValueError(f"noise_scale must be positive and range_scale within 0.8-1.2, "
                             f"got {self.noise_scale}, {self.range_scale}")
        missing = {"dark", "room", "sunlight"} - set(self.ambient_kcps)
        if missing:
            raise ValueError(f"ambient_kcps needs a rate for {', '.join(sorted(missing))}")

    def replace(self, **changes: Any) -> Physics:
        """A copy with some fields changed (named ``custom`` unless a name is given)."""
        changes.setdefault("name", "custom")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for a recording's ``meta`` (provenance only; nothing reads it back)."""
        out = dataclasses.asdict(self)
        out["ambient_kcps"] = dict(self.ambient_kcps)
        return out


IDEAL = Physics(name="ideal")
FITTED = Physics(
    name="fitted", distance_model="radial", target_excess_mm=9.7, sigma_bias=3.7,
    noise_scale=1.3, detect_snr=2.0, ambient_noise_gain=10.0,
    ambient_kcps={"dark": 0.0, "room": 0.5, "sunlight": 200.0})
"""``tof-tracker validate`` (docs/validation.md): the paper's dark table fits best with a
radial distance, a 10 mm range excess on the foam and weak returns reading 3.7 range
sigmas long (stage 2), noise 1.3 times the model's sigma (stage 3); room light as dim as
0.5 kcps/SPAD with ten times the shot noise's effect on timing, and weak returns reported
down to a signal-to-noise ratio of 2 (stage 4: the real program never met an empty zone
in room light). ``sunlight`` is not in the paper: its rate stays the earlier assumption."""
PRESETS: dict[str, Physics] = {"fitted": FITTED, "ideal": IDEAL}
DEFAULT = FITTED


def physics_preset(value: str | Physics | None) -> Physics:
    """A preset by name (``None``: the default), or a :class:`Physics` as it is."""
    if value is None:
        return DEFAULT
    if isinstance(value, Physics):
        return value
    try:
        return PRESETS[value]
    except KeyError:
        raise ValueError(f"unknown physics {value!r}; choose one of "
                         f"{', '.join(PRESETS)}") from None
