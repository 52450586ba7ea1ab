"""The calibration API tests run the service in this process on a simulated rig whose target
the test puts down (tests/zone_support.py's movable scene)."""

from zone_support import firmware  # noqa: F401 - a fixture, registered by importing it
