"""``tof-tracker selftest``: the guided first-boot check of real sensors (or the emulator)."""
