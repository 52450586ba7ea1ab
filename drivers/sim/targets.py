"""What the simulated sensors see move: the paper's foam cylinder, or a person on two legs.

A :class:`SimTarget` follows a :class:`~drivers.sim.motion.Trajectory` and turns into the
vertical cylinders the ray caster knows (:class:`~drivers.sim.raycast.Cylinder`) at each
moment. Its position always means the point the tracking should report: the cylinder's
axis, or for a person the point midway between the legs.

Shapes
------
* ``cylinder``: one vertical cylinder of ``radius_mm`` and ``height_mm`` standing on the
  floor (the paper's fabric-covered tripod with a 10 cm foam cylinder).
* ``person``: two legs below a torso (sizes of an adult, all assumptions: ``LEG_*`` and
  ``TORSO_*`` below). The legs stand side by side across the direction of motion and swing
  along it while the person moves (a gait of ``GAIT_HZ`` strides, the swing growing with
  speed up to ``GAIT_SWING_MM``); a person standing still faces +y (into the frame). With
  the sensors 500 mm above the floor the level zones mostly see the legs: the gap between
  them, the leg in front hiding the other, and the torso only in the top rows. ``radius_mm``
  and ``height_mm`` are ignored for this shape.

Material
--------
``excess_mm`` is how much farther than its surface the chip reads the target: at 940 nm
foam and fabric scatter light below the surface, so the returning pulse is late (the
paper's Table 2, back-computed with its program's geometry, puts the real chips 18-68 mm
beyond the foam's near surface, ``docs/validation.md``). ``None`` takes the scene's
physics default (:class:`drivers.sim.physics.Physics`); boards, floor and walls read no
excess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from drivers.sim.motion import Trajectory
from drivers.sim.raycast import Cylinder

TargetShape = Literal["cylinder", "person"]
TARGET_SHAPES: tuple[TargetShape, ...] = ("cylinder", "person")

TARGET_HEIGHT_MM = 1500.0
TARGET_REFLECTANCE = 0.5
PERSON_RADIUS_MM = 150.0
"""A person as one cylinder (the ``walk`` scenario's stand-in, and its configured radius)."""
PERSON_REFLECTANCE = 0.4
LEG_RADIUS_MM = 65.0
"""A trousered leg at knee height: about 13 cm across (assumption)."""
LEG_SPACING_MM = 190.0
"""Centre to centre of the two legs, standing (assumption: hip width)."""
LEG_HEIGHT_MM = 820.0
"""Floor to crotch (assumption); the torso starts here."""
TORSO_RADIUS_MM = 160.0
TORSO_TOP_MM = 1750.0
GAIT_HZ = 0.9
"""Full strides per second while walking (assumption: about 1.8 steps a second)."""
GAIT_SWING_MM = 160.0
"""Front-back excursion of each leg from the mid-point at 1 m/s and faster (assumption)."""
_HEADING_DT_S = 0.05


@dataclass(frozen=True)
class SimTarget:
    """A moving target: a cylinder, or a person (module doc); positions are its axis."""

    trajectory: Trajectory
    radius_mm: float = 50.0
    reflectance: float = TARGET_REFLECTANCE
    height_mm: float = TARGET_HEIGHT_MM
    shape: TargetShape = "cylinder"
    excess_mm: float | None = None

    def __post_init__(self) -> None:
        if self.shape not in TARGET_SHAPES:
            raise ValueError(f"shape must be one of {', '.join(TARGET_SHAPES)}, "
                             f"got {self.shape!r}")
        if not self.radius_mm > 0:
            raise ValueError(f"radius_mm must be positive, got {self.radius_mm}")

    def cylinders(self, t_s: float, floor_z_mm: float, default_excess_mm: float
                  ) -> list[Cylinder]:
        """The cylinders this target is made of at ``t_s`` (none while it is absent)."""
        where = self.trajectory.at(t_s)
        if where is None:
            return []
        excess = default_excess_mm if self.excess_mm is None else self.excess_mm
        x, y = where[1], where[2]
        if self.shape == "cylinder":
            return [Cylinder(x, y, self.radius_mm, floor_z_mm, floor_z_mm + self.height_mm,
                             self.reflectance, excess)]
        return self._person(t_s, x, y, floor_z_mm, excess)

    def _person(self, t_s: float, x: float, y: float, floor_z: float, excess: float
                ) -> list[Cylinder]:
        (hx, hy), speed = self._heading(t_s, x, y)
        swing = GAIT_SWING_MM * min(speed / 1000.0, 1.0) * math.sin(2 * math.pi * GAIT_HZ * t_s)
        side_x, side_y = hy, -hx  # to the person's right
        half = LEG_SPACING_MM / 2.0
        legs = [Cylinder(x + sign * half * side_x + sign * swing * hx,
                         y + sign * half * side_y + sign * swing * hy, LEG_RADIUS_MM,
                         floor_z, floor_z + LEG_HEIGHT_MM, self.reflectance, excess)
                for sign in (1.0, -1.0)]
        torso = Cylinder(x, y, TORSO_RADIUS_MM, floor_z + LEG_HEIGHT_MM, floor_z + TORSO_TOP_MM,
                         self.reflectance, excess)
        return [*legs, torso]

    def _heading(self, t_s: float, x: float, y: float) -> tuple[tuple[float, float], float]:
        """Unit direction of motion and speed (mm/s); +y and 0 when standing still."""
        ahead = self.trajectory.at(t_s + _HEADING_DT_S)
        if ahead is None:
            behind = self.trajectory.at(t_s - _HEADING_DT_S)
            if behind is None:
                return (0.0, 1.0), 0.0
            dx, dy = x - behind[1], y - behind[2]
        else:
            dx, dy = ahead[1] - x, ahead[2] - y
        step = math.hypot(dx, dy)
        if step < 1e-6:
            return (0.0, 1.0), 0.0
        return (dx / step, dy / step), step / _HEADING_DT_S
