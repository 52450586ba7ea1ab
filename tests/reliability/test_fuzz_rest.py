"""The REST API fuzzed from its own OpenAPI as an outsider would: with the token and a 2 s
limit on every request (``schemathesis.toml`` beside this file), each operation alone and
then statefully (sequences that follow the document's links: a job's id into
``GET``/``DELETE /api/jobs/{job_id}``, a recording's name into its download and delete).

The service runs under uvicorn on 127.0.0.1 (real acquisition over the emulated rig, so
writes really pause, reconfigure, capture, record and delete). No answer may be a 5xx,
take longer than 2 s, or differ from its documented status, content type, headers and
schema. ``test_schemathesis_run_with_the_stateful_phase_is_clean`` runs the schemathesis
command line itself, every phase, as a user would; the parametrized tests fuzz each
operation from pytest (also on a replaying service, for the replay controls). Bounded and
seeded, so the run is repeatable and short.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from rel_support import TARGET_XY_MM, TEST_BACKOFF, make_settings, uvicorn_on_loopback
from schemathesis.config import SchemathesisConfig
from service_support import replay_app, write_clock_recording

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.firmware import load_firmware
from drivers.sim.scene import Scene

TOKEN = "fuzz-token"
CONFIG_FILE = Path(__file__).with_name("schemathesis.toml")
CONFIG = SchemathesisConfig.from_str(
    CONFIG_FILE.read_text(encoding="utf-8").replace("${TOF_TRACKER_AUTH_TOKEN}", TOKEN))
EXAMPLES_PER_OPERATION = 12

_STATE = Path(tempfile.mkdtemp(prefix="tof-fuzz-"))
_SETTINGS = make_settings(_STATE, auth_token=TOKEN)
_RIG = sim_rig(_SETTINGS, load_firmware(None, None, use_env=False),
               scene=Scene.paper_rig(target_xy_mm=TARGET_XY_MM))
APP = create_app(_SETTINGS, "sim", sources=lambda: _RIG.sources, backoff=TEST_BACKOFF)
schema = schemathesis.openapi.from_dict(APP.openapi(), config=CONFIG)

_REPLAY_STATE = Path(tempfile.mkdtemp(prefix="tof-fuzz-replay-"))
REPLAY_APP = replay_app(make_settings(_REPLAY_STATE, auth_token=TOKEN, ranging_hz=10),
                        write_clock_recording(_REPLAY_STATE / "clock.jsonl"),
                        backoff=TEST_BACKOFF)
replay_schema = schemathesis.openapi.from_dict(REPLAY_APP.openapi(), config=CONFIG)


@pytest.fixture(scope="module")
def base_url() -> Iterator[str]:
    """The service under uvicorn on a free 127.0.0.1 port, sensors delivering; stopped after."""
    with uvicorn_on_loopback(APP) as url:
        yield url


@pytest.fixture(scope="module")
def replay_url() -> Iterator[str]:
    with uvicorn_on_loopback(REPLAY_APP) as url:
        yield url


def _check(case: Any, url: str) -> None:
    # every built-in check, as schemathesis.toml configures them: no 5xx (but GET
    # /api/health's documented 503), documented status, content type, headers and body,
    # schema-invalid input refused, the token not ignored, no answer over 2 s
    case.validate_response(case.call(base_url=url))


@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_operation_never_5xx_and_matches_schema(case: Any, base_url: str) -> None:
    _check(case, base_url)


@replay_schema.include(path_regex="^/api/replay").parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_replay_controls_never_5xx_and_match_schema(case: Any, replay_url: str) -> None:
    _check(case, replay_url)


def test_schemathesis_run_with_the_stateful_phase_is_clean(base_url: str,
                                                           tmp_path: Path) -> None:
    """``schemathesis run`` with every phase (examples, coverage, fuzzing, stateful)."""
    env = {**os.environ, "TOF_TRACKER_AUTH_TOKEN": TOKEN}
    run = subprocess.run(
        [sys.executable, "-m", "schemathesis.cli", "--config-file", str(CONFIG_FILE), "run",
         f"{base_url}/openapi.json", "--no-color"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    out = run.stdout + run.stderr
    assert run.returncode == 0, out[-6000:]
    stateful = re.search(r"Stateful \(in [^)]*\)\s+Scenarios:\s+(\d+)\s+API Links:\s+(\d+) "
                         r"covered / (\d+) selected", out)
    assert stateful is not None, out[-3000:]
    scenarios, covered, selected = (int(g) for g in stateful.groups())
    # the links are in the document and the phase follows them (jobs and recordings)
    assert scenarios >= 10 and selected >= 9 and covered >= 9, stateful.group(0)


def test_config_null_means_keep(base_url: str) -> None:
    """The published schema lets every ConfigPatch key be null, and says "omitted keys keep
    their value"; a client following it (sending null for "no change") must not get 422."""
    body = schema.raw_schema["paths"]["/api/config"]["put"]["requestBody"]
    props = body["content"]["application/json"]["schema"]["properties"]
    nullable = [k for k, v in props.items()
                if any(alt.get("type") == "null" for alt in v.get("anyOf", []))]
    if not nullable:
        pytest.skip("the schema no longer allows null")
    auth = {"Authorization": f"Bearer {TOKEN}"}
    before = httpx.get(f"{base_url}/api/config", timeout=5).json()
    response = httpx.put(f"{base_url}/api/config", json={k: None for k in nullable},
                         headers=auth, timeout=10)
    assert response.status_code == 200, response.text
    after = httpx.get(f"{base_url}/api/config", timeout=5).json()
    assert {k: after[k] for k in nullable} == {k: before[k] for k in nullable}
