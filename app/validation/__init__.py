"""The simulator checked against the paper's real measurements (``tof-tracker validate``)."""
