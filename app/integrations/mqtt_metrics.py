"""The MQTT connection in ``/metrics``: read from the publisher's status at scrape time."""

from __future__ import annotations

from collections.abc import Iterator

from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from app.integrations.mqtt import MqttPublisher


class MqttCollector(Collector):
    """``tof_tracker_mqtt_*``: connected, pending, published, connects, attempts."""

    def __init__(self, publisher: MqttPublisher) -> None:
        self.publisher = publisher

    def collect(self) -> Iterator[Metric]:
        st = self.publisher.status
        yield GaugeMetricFamily("tof_tracker_mqtt_connected",
                                "1 while connected to the MQTT broker",
                                value=1.0 if st.state == "connected" else 0.0)
        yield GaugeMetricFamily("tof_tracker_mqtt_pending",
                                "messages waiting for the broker (one per topic at most)",
                                value=float(self.publisher.pending))
        yield CounterMetricFamily("tof_tracker_mqtt_published",
                                  "messages the broker acknowledged", value=float(st.published))
        yield CounterMetricFamily("tof_tracker_mqtt_replaced",
                                  "messages superseded by a newer one before they were sent",
                                  value=float(self.publisher.outbox.replaced))
        yield CounterMetricFamily("tof_tracker_mqtt_connects", "successful connections",
                                  value=float(st.connects))
        yield CounterMetricFamily("tof_tracker_mqtt_attempts", "connection attempts",
                                  value=float(st.attempts))
