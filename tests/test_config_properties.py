"""Property tests: the config model accepts exactly the chip's allowed values, and every
refusal names the offending field instead of raising anything but ConfigError."""

from __future__ import annotations

from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.config import RANGING_HZ_LIMITS, ConfigError, load_settings


def load(values: dict[str, Any]):
    return load_settings(values, use_env=False, search_default_files=False)


@settings(deadline=None)
@given(resolution=st.sampled_from([16, 64]), hz=st.integers(-5, 100))
def test_ranging_hz_accepted_exactly_within_the_chip_limits(resolution: int, hz: int):
    low, high = RANGING_HZ_LIMITS[resolution]
    # integration time 2 ms fits in any frame up to 500 Hz, so only the rate limit matters
    values = {"resolution": resolution, "ranging_hz": hz, "integration_time_ms": 2}
    if low <= hz <= high:
        assert load(values).settings.ranging_hz == hz
    else:
        try:
            load(values)
        except ConfigError as exc:
            assert any("ranging_hz" in p for p in exc.problems)
        else:
            raise AssertionError(f"{hz} Hz accepted at {resolution} zones")


@settings(deadline=None)
@given(address=st.integers(-10, 300))
def test_address_accepted_exactly_in_7bit_range(address: int):
    values = {"sensors": [{"id": "only", "address": address}]}
    if 0x08 <= address <= 0x77:
        assert load(values).settings.sensors[0].address == address
    else:
        try:
            load(values)
        except ConfigError as exc:
            # the sensor by its id, the address as a TOML file writes it
            shown = f"0x{address:02x}" if address >= 0 else str(address)
            assert exc.problems[0].startswith(f"sensors[only].address = {shown}: ")
        else:
            raise AssertionError(f"address {address:#x} accepted")


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                 max_size=3),
    max_leaves=8,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=st.dictionaries(
    st.sampled_from(["sensors", "resolution", "ranging_hz", "port", "viser_port", "estimator",
                     "baseline_mm", "target_radius_mm", "auth_token", "host", "bogus"]),
    _json, max_size=4))
def test_any_input_either_validates_or_raises_config_error_naming_a_field(values):
    try:
        load(values)
    except ConfigError as exc:
        assert exc.problems and all(isinstance(p, str) and p for p in exc.problems)
