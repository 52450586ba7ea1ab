"""The simulated rig: scene, ray casting, motion, scenarios and the rendering child process.

``drivers.sim.Scene`` (``contracts.md``) is handed on from :mod:`drivers.sim.scene`; the
other modules are imported by their own names.
"""

from drivers.sim.scene import LIGHTINGS, Lighting, Scene, SensorError, SimTarget

__all__ = ["LIGHTINGS", "Lighting", "Scene", "SensorError", "SimTarget"]
