"""The service fixtures shared with the other zone/history tests (tests/zone_support.py)."""

from zone_support import firmware  # noqa: F401 - a fixture, registered by importing it
