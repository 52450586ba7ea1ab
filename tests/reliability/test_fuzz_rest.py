"""Every REST operation fuzzed from our own OpenAPI: no 5xx, every answer matches its schema.

schemathesis generates requests (valid and invalid) for each operation in
``/openapi.json`` and sends them over HTTP to the service running under uvicorn on
127.0.0.1 (real acquisition over the emulated rig, so reads see real snapshots and writes
really pause, reconfigure and record). Bounded: a few examples per operation,
derandomized, so the run is short and repeatable.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from rel_support import TARGET_XY_MM, TEST_BACKOFF, make_settings, uvicorn_on_loopback
from schemathesis.specs.openapi.checks import positive_data_acceptance

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.firmware import load_firmware
from drivers.sim.scene import Scene

EXAMPLES_PER_OPERATION = 12
"""Small enough that the whole module runs in well under two minutes on 2 shared cores."""

_STATE = Path(tempfile.mkdtemp(prefix="tof-fuzz-"))
_SETTINGS = make_settings(_STATE)
_RIG = sim_rig(_SETTINGS, load_firmware(None, None, use_env=False),
               scene=Scene.paper_rig(target_xy_mm=TARGET_XY_MM))
APP = create_app(_SETTINGS, "sim", sources=lambda: _RIG.sources, backoff=TEST_BACKOFF)
schema = schemathesis.openapi.from_dict(APP.openapi())


@pytest.fixture(scope="module")
def base_url() -> Iterator[str]:
    """The service under uvicorn on a free 127.0.0.1 port, sensors delivering; stopped after."""
    with uvicorn_on_loopback(APP) as url:
        yield url


SLOW = "/api/background"
"""Each call captures ``max(5, ranging_hz)`` frame pairs (a second at the default 15 Hz, five
at 1 Hz) and it has no inputs: two examples, run first, before the fuzzed PUT /api/config
may have slowed the chips down."""


def _check(case: Any, base_url: str) -> None:
    response = case.call(base_url=base_url, timeout=20)
    # /api/health is 503 by contract while no sensor delivers; every other 5xx is a bug
    if not (case.path == "/api/health" and response.status_code == 503):
        assert response.status_code < 500, (case.method, case.path, response.text[:300])
    # Every other built-in check runs (status code documented, content type, response
    # body and headers match their schema, schema-invalid input refused). Not
    # "positive data acceptance": PUT /api/config is checked again against the whole
    # Settings model, so a schema-valid patch can be a documented 422 (8x8 at 60 Hz);
    # explicit nulls, the one mismatch it found, are pinned in test_config_null_means_keep.
    case.validate_response(response, excluded_checks=[positive_data_acceptance])


@schema.include(path=SLOW).parametrize()
@settings(max_examples=2, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_background_never_5xx_and_matches_schema(case: Any, base_url: str) -> None:
    _check(case, base_url)


@schema.exclude(path=SLOW).parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_operation_never_5xx_and_matches_schema(case: Any, base_url: str) -> None:
    _check(case, base_url)


def test_config_null_means_keep(base_url: str) -> None:
    """The published schema lets every ConfigPatch key be null, and says "omitted keys keep
    their value"; a client following it (sending null for "no change") must not get 422."""
    body = schema.raw_schema["paths"]["/api/config"]["put"]["requestBody"]
    props = body["content"]["application/json"]["schema"]["properties"]
    nullable = [k for k, v in props.items()
                if any(alt.get("type") == "null" for alt in v.get("anyOf", []))]
    if not nullable:
        pytest.skip("the schema no longer allows null")
    before = httpx.get(f"{base_url}/api/config", timeout=5).json()
    response = httpx.put(f"{base_url}/api/config", json={k: None for k in nullable},
                         timeout=10)
    assert response.status_code == 200, response.text
    after = httpx.get(f"{base_url}/api/config", timeout=5).json()
    assert {k: after[k] for k in nullable} == {k: before[k] for k in nullable}
