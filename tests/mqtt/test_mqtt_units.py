"""The publisher's decisions without a broker: rates, thresholds, debounce, bounds, config."""

from __future__ import annotations

import itertools
import json
import socket
from pathlib import Path

import pytest

from app.cli import main
from app.config import ConfigError, load_settings
from app.integrations.mqtt_settings import MqttSettings, slugify
from app.integrations.outbox import Message, Outbox
from app.integrations.service_bridge import build_publisher, dashboard_url
from app.integrations.states import PositionGate, PresenceDebounce, SensorReporter
from app.integrations.topics import Topics
from app.service.snapshot import SensorHealth


def _pos(x: float | None, y: float | None, valid: bool = True,
         estimator: str = "best") -> dict[str, object]:
    return {"valid": valid, "x_mm": x, "y_mm": y, "estimator": estimator}


def test_position_gate_limits_a_moving_target_to_the_configured_rate() -> None:
    gate = PositionGate(hz=2.0, min_change_mm=20.0, heartbeat_s=60.0)
    sent = [t / 15 for t in range(150)  # 10 s at 15 Hz, moving 30 mm per frame
            if gate.due(t / 15, _pos(30.0 * t, 500.0))]
    assert 19 <= len(sent) <= 21
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert min(gaps) >= 0.5 - 1e-6


def test_position_gate_keeps_a_still_target_quiet_until_the_heartbeat() -> None:
    gate = PositionGate(hz=2.0, min_change_mm=20.0, heartbeat_s=30.0)
    jitter = [(-4.0, 3.0), (5.0, -2.0), (1.0, 6.0), (-3.0, -5.0)]
    sent = [t / 15 for t in range(15 * 65)  # 65 s of a target jittering by < 10 mm
            if gate.due(t / 15, _pos(400 + jitter[t % 4][0], 300 + jitter[t % 4][1]))]
    assert sent == [0.0, pytest.approx(30.0), pytest.approx(60.0)]


def test_position_gate_sends_a_change_of_validity_or_estimator_at_once() -> None:
    gate = PositionGate(hz=2.0, min_change_mm=20.0, heartbeat_s=60.0)
    assert gate.due(0.0, _pos(400, 300))
    assert not gate.due(0.6, _pos(405, 300))
    assert gate.due(1.2, _pos(None, None, valid=False))   # target gone
    assert not gate.due(1.8, _pos(None, None, valid=False))
    assert gate.due(2.4, _pos(None, None, valid=False, estimator="paper"))
    assert not gate.due(2.5, _pos(600, 300))               # still inside the rate limit
    assert gate.due(2.9, _pos(600, 300))


def test_presence_turns_on_at_once_and_off_only_after_the_delay() -> None:
    presence = PresenceDebounce(off_delay_s=1.0)
    assert presence.update(0.0, False) is False  # the first call always reports
    assert presence.update(0.1, True) is True
    assert presence.update(0.5, False) is None   # a one-frame dropout: still ON
    assert presence.update(0.6, True) is None
    assert presence.update(1.5, False) is None   # 0.9 s without a target
    assert presence.update(1.61, False) is False
    assert presence.update(5.0, False) is None


def _health(state: str, frames: int, errors: int = 0) -> SensorHealth:
    return SensorHealth(sensor_id="left", state=state, frames=frames,  # type: ignore[arg-type]
                        errors=errors)


def test_sensor_reports_on_change_and_measure_the_frame_rate_over_the_window() -> None:
    reporter = SensorReporter(interval_s=30.0)
    first = reporter.report(0.0, _health("ok", 0))
    assert first is not None and first["frame_rate_hz"] is None  # nothing to measure yet
    assert reporter.report(1.0, _health("ok", 15)) is None
    second = reporter.report(3.0, _health("ok", 45))              # the follow-up at 3 s
    assert second is not None and second["frame_rate_hz"] == 15.0
    assert reporter.report(20.0, _health("ok", 300)) is None
    failed = reporter.report(21.0, _health("retrying", 300, errors=1))
    assert failed is not None and failed["state"] == "retrying" and failed["frame_rate_hz"] == 0
    again = reporter.report(22.0, _health("retrying", 300, errors=2))  # each new error
    assert again is not None and again["errors"] == 2
    ok = reporter.report(30.0, _health("ok", 310, errors=2))
    assert ok is not None and ok["state"] == "ok"
    assert reporter.report(59.0, _health("ok", 745, errors=2)) is None
    periodic = reporter.report(60.0, _health("ok", 760, errors=2))
    assert periodic is not None and periodic["frame_rate_hz"] == 15.0


async def test_outbox_keeps_one_message_per_topic_the_newest() -> None:
    box = Outbox()
    for i in range(10_000):  # a broker away for 11 minutes of 15 Hz snapshots
        box.put(Message("rig/position", str(i).encode()))
        box.put(Message(f"rig/zone/{i % 3}", b"ON"))
    assert len(box) == 4 and box.replaced == 2 * 10_000 - 4
    assert (await box.get()).payload == b"9999"
    box.put_back(Message("rig/position", b"older"))
    box.put(Message("rig/position", b"newer"))
    box.put_back(Message("rig/position", b"stale"))  # a newer one holds the topic
    drained = [box.pop() for _ in range(4)]
    assert drained[0] == Message("rig/position", b"newer")
    assert {m.topic for m in drained if m is not None} == {"rig/position", "rig/zone/0",
                                                          "rig/zone/1", "rig/zone/2"}
    assert box.pop() is None


def test_outbox_is_bounded_even_with_endless_distinct_topics() -> None:
    box = Outbox(max_topics=100)
    for i in range(1000):
        box.put(Message(f"t/{i}", b"x"))
    assert len(box) == 100 and box.evicted == 900
    assert box.pending_topics()[0] == "t/900"


def test_topics_follow_the_contract() -> None:
    t = Topics.from_settings(MqttSettings(host="b", node_id="hall", base_topic="home/tof",
                                          discovery_prefix="ha"))
    assert t.availability == "home/tof/hall/availability"
    assert t.position == "home/tof/hall/position"
    assert t.presence == "home/tof/hall/presence"
    assert t.zone("desk") == "home/tof/hall/zone/desk"
    assert t.sensor("left") == "home/tof/hall/sensor/left"
    assert t.config("binary_sensor", "zone_desk") == "ha/binary_sensor/hall/zone_desk/config"
    assert t.is_config("ha/sensor/hall/x/config")
    assert not t.is_config("ha/sensor/other/x/config")
    assert t.is_zone_state("home/tof/hall/zone/desk")
    assert not t.is_zone_state("home/tof/hall/zone/desk/extra")


def test_node_id_defaults_to_the_slugified_host_name() -> None:
    assert slugify("Kitchen Pi.local") == "kitchen-pi-local"
    assert slugify("  ") == "tof-tracker"
    node = MqttSettings().node_id
    assert node and all(c.isalnum() or c in "-_" for c in node)


def test_env_vars_follow_the_nested_scheme_and_merge_with_the_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[mqtt]\nhost = "broker.lan"\nport = 1884\nusername = "rig"\n'
                   'password = "from-file"\n')
    monkeypatch.setenv("TOF_TRACKER_MQTT__PORT", "8883")
    monkeypatch.setenv("TOF_TRACKER_MQTT__NODE_ID", "hall")
    monkeypatch.setenv("TOF_TRACKER_MQTT__POSITION_HZ", "0.5")
    loaded = load_settings(config_file=cfg)
    mqtt = loaded.settings.mqtt
    assert (mqtt.host, mqtt.port, mqtt.node_id, mqtt.position_hz) == ("broker.lan", 8883,
                                                                      "hall", 0.5)
    assert mqtt.password is not None and mqtt.password.get_secret_value() == "from-file"
    assert loaded.sources["mqtt.host"] == str(cfg)
    assert loaded.sources["mqtt.port"] == "environment"
    public = loaded.settings.public_dict()["mqtt"]
    assert public["password"] == "***" and "from-file" not in json.dumps(public)


@pytest.mark.parametrize(("values", "message"), [
    ({"node_id": "kitchen pi"}, "mqtt.node_id = 'kitchen pi': must be 1-64 letters"),
    ({"password": "x"}, "password is set without username"),
    ({"base_topic": "tof/#"}, "wildcards"),
    ({"base_topic": "/tof"}, "leading or trailing '/'"),
    ({"tls": True, "ca_file": "missing-ca.pem"}, "no such file"),
    ({"ca_file": "ca.pem"}, "tls is false"),
    ({"position_hz": 0}, "mqtt.position_hz = 0"),
    ({"port": 70000}, "mqtt.port = 70000"),
    ({"hostname": "b"}, "mqtt.hostname: unknown setting"),
])
def test_bad_mqtt_settings_are_one_clear_line(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_settings({"mqtt": {"host": "broker", **values}}, use_env=False,
                      search_default_files=False)
    assert len(err.value.problems) == 1
    assert message in err.value.problems[0]


def test_mqtt_is_off_without_a_host() -> None:
    settings = load_settings({}, use_env=False, search_default_files=False).settings
    assert not settings.mqtt.enabled


def test_config_show_names_each_mqtt_key_and_where_it_came_from(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[mqtt]\nhost = "broker.lan"\nusername = "rig"\n')
    monkeypatch.setenv("TOF_TRACKER_MQTT__PASSWORD", "hunter2")
    assert main(["config", "show", "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "[mqtt]" in out
    assert f'  host = "broker.lan"  # {cfg}' in out
    assert '  password = "***"  # environment' in out and "hunter2" not in out
    assert "  port = 1883  # default" in out


def test_a_bad_mqtt_env_var_is_a_one_line_cli_error(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("TOF_TRACKER_MQTT__PORT", "eighteen")
    assert main(["config", "show"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tof-tracker: config error: mqtt.port = 'eighteen': must be a "
                   "valid integer, unable to parse string as an integer (from environment)"]


def test_the_device_links_to_the_dashboard_this_host_serves() -> None:
    def url(**values: object) -> str:
        settings = load_settings({"mqtt": {"host": "b"}, **values}, use_env=False,
                                 search_default_files=False).settings
        return dashboard_url(settings)

    assert url(host="192.168.1.20", port=8001) == "http://192.168.1.20:8001/"
    assert url(host="0.0.0.0") == f"http://{socket.gethostname()}:8000/"
    assert url(host="::1") == "http://[::1]:8000/"
    assert url(mqtt={"host": "b", "dashboard_url": "https://rig.example:8443/"}) == \
        "https://rig.example:8443/"


def test_no_publisher_without_a_host() -> None:
    settings = load_settings({}, use_env=False, search_default_files=False).settings
    assert build_publisher(settings, ["left", "right"], controls=None) is None  # type: ignore[arg-type]
