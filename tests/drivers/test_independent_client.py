"""A host written separately from ST's sequence agrees with the driver on every zone."""

from __future__ import annotations

import numpy as np
import pytest
from independent_client import Client, ClientError

from drivers import registers as R
from drivers.emulator import EmulatedBus


def _both(scene, clock, make_driver, bundle, gen, resolution, hz, outputs):
    client_bus = EmulatedBus(scene, "right", clock=clock)
    client = Client(client_bus, gen, footer=bundle.footer_bytes, sleep=clock.advance)
    client.boot(bundle.image, bundle.default_config, bundle.xtalk, bundle.nvm_cmd)
    client.configure(resolution, hz)
    client.start()
    drv_bus = EmulatedBus(scene, "right", clock=clock)
    drv = make_driver(drv_bus, firmware=bundle, outputs=outputs)
    drv.init()
    drv.set_resolution(resolution)
    drv.set_ranging_frequency_hz(hz)
    drv.start_ranging()
    clock.advance(1.0 / hz)
    assert client.ready()
    drv.wait_for_frame()
    return client.frame(), drv.get_ranging_data(), client, drv


@pytest.mark.parametrize("gen", ["1.x", "2.x"])
@pytest.mark.parametrize(("resolution", "hz"), [(16, 30), (64, 10)])
def test_client_and_driver_agree_on_every_zone(scene, clock, make_driver, fw1, synthetic_2x,
                                                gen, resolution, hz):
    bundle = fw1 if gen == "1.x" else synthetic_2x
    frame, result, client, drv = _both(scene, clock, make_driver, bundle, gen,
                                       resolution, hz, R.ALL_OUTPUTS)
    # both enable ST's full default set (incl. motion) and size the frame independently
    assert client.size == drv.bytes_per_frame
    for name in ("distance_mm", "target_status", "nb_target_detected", "range_sigma_mm",
                 "signal_per_spad", "ambient_per_spad", "reflectance"):
        ours = getattr(result, name)
        assert ours is not None, name
        np.testing.assert_array_equal(ours, np.array(frame.zones[name]), err_msg=name)
    assert frame.stream != 255 and result.stream_count != 255
    assert (result.nb_target_detected > 0).any()


def test_client_agrees_with_the_service_output_set(scene, clock, make_driver, fw1):
    frame, result, _, _ = _both(scene, clock, make_driver, fw1, "1.x", 64, 15,
                             R.SERVICE_OUTPUTS)
    np.testing.assert_array_equal(result.distance_mm, frame.zones["distance_mm"])
    np.testing.assert_array_equal(result.range_sigma_mm, frame.zones["range_sigma_mm"])
    assert result.reflectance is None


def test_a_truncated_image_fails_the_chips_boot_check(scene, clock, fw1):
    # The chip, not the driver, refuses it: the independent client sees the FW-check poll
    # (page 1, 0x21 bit 4) never set.
    bus = EmulatedBus(scene, "left", clock=clock)
    client = Client(bus, "1.x", sleep=clock.advance)
    with pytest.raises(ClientError, match="poll 0x0021 timeout"):
        client.boot(fw1.image[:80_000], fw1.default_config, fw1.xtalk, fw1.nvm_cmd)
    assert bus.chip("left").image is None
