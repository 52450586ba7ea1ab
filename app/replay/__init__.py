"""Replay controls for ``serve --replay``: pause, seek and speed while it plays."""
