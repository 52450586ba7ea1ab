"""Prometheus metrics for ``GET /metrics``, one registry per app (tests build many apps)."""

from __future__ import annotations

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    disable_created_metrics,
    generate_latest,
)
from prometheus_client.exposition import CONTENT_TYPE_LATEST

disable_created_metrics()  # the *_created series only add noise to scrapes

_LATENCY_BUCKETS_S = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
_PROCESSING_BUCKETS_S = (0.0001, 0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.05, 0.1)


class Metrics:
    """Every figure the service exports; names prefixed ``tof_tracker_``."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.frames = Counter("tof_tracker_frames", "frames read per sensor", ["sensor"],
                              registry=r)
        self.i2c_errors = Counter("tof_tracker_i2c_errors", "sensor faults (I2C errors, "
                                  "timeouts, bad data) per sensor", ["sensor"], registry=r)
        self.frames_missed = Counter("tof_tracker_frames_missed", "chip frames overwritten "
                                     "before they were read, per sensor", ["sensor"],
                                     registry=r)
        self.reinits = Counter("tof_tracker_reinits", "sensor (re-)initialisations",
                               ["sensor"], registry=r)
        self.frame_rate = Gauge("tof_tracker_frame_rate_hz", "frames per second per sensor "
                                "(moving average)", ["sensor"], registry=r)
        self.sensor_ok = Gauge("tof_tracker_sensor_ok", "1 while the sensor delivers frames",
                               ["sensor"], registry=r)
        self.snapshots = Counter("tof_tracker_snapshots", "snapshots published", registry=r)
        self.processing = Histogram("tof_tracker_processing_seconds", "tracking pipeline "
                                    "time per frame pair", buckets=_PROCESSING_BUCKETS_S,
                                    registry=r)
        self.latency = Histogram("tof_tracker_latency_seconds", "end-to-end latency: frame "
                                 "read to WebSocket send", buckets=_LATENCY_BUCKETS_S,
                                 registry=r)
        self.ws_clients = Gauge("tof_tracker_ws_clients", "connected WebSocket clients",
                                registry=r)
        self.ws_dropped = Counter("tof_tracker_ws_dropped_sends", "snapshots replaced in a "
                                  "slow client's slot before they were sent", registry=r)
        self.ws_rejected = Counter("tof_tracker_ws_rejected", "WebSocket connections refused",
                                   ["reason"], registry=r)
        self.history_dropped = Counter("tof_tracker_history_dropped_rows", "history rows "
                                       "lost (queue full, or a failed write such as a full "
                                       "disk)", registry=r)

    def render(self) -> bytes:
        return generate_latest(self.registry)
