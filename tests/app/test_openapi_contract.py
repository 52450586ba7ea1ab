"""The OpenAPI document a client relies on: every answer typed, one error schema, links."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

ERROR_REF = "#/components/schemas/ErrorBody"


@pytest.fixture
def spec(sim_client: TestClient) -> dict[str, Any]:
    spec: dict[str, Any] = sim_client.get("/openapi.json").json()
    return spec


def operations(spec: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [(method.upper(), path, op) for path, item in spec["paths"].items()
            for method, op in item.items()]


def test_every_answer_of_every_operation_has_a_schema(spec: dict[str, Any]) -> None:
    untyped = []
    for method, path, op in operations(spec):
        for status, response in op["responses"].items():
            if status == "204":
                assert "content" not in response, (method, path)
                continue
            content = response.get("content", {})
            if not content or any(not media.get("schema") for media in content.values()):
                untyped.append(f"{method} {path} {status}")
    assert untyped == []  # e.g. GET /api/config had none before issue 18


def test_every_error_answer_is_the_one_error_body(spec: dict[str, Any]) -> None:
    others = []
    for method, path, op in operations(spec):
        for status, response in op["responses"].items():
            if int(status) < 400 or path == "/api/health":  # health's 503 is HealthOut
                continue
            schema = response["content"]["application/json"]["schema"]
            if schema.get("$ref") != ERROR_REF:
                others.append(f"{method} {path} {status}: {schema}")
    assert others == []
    schemas = spec["components"]["schemas"]
    assert "HTTPValidationError" not in schemas and "ValidationError" not in schemas
    assert set(schemas["ErrorBody"]["required"]) == {"error", "detail"}


def test_config_is_typed_from_the_settings_model(spec: dict[str, Any],
                                                 sim_client: TestClient) -> None:
    ref = spec["paths"]["/api/config"]["get"]["responses"]["200"]["content"][
        "application/json"]["schema"]["$ref"]
    assert ref.endswith("/ConfigOut")
    props = spec["components"]["schemas"]["ConfigOut"]["properties"]
    running = sim_client.get("/api/config").json()
    assert set(props) == set(running)  # every key the answer has is documented, and only those


def test_job_answers_link_to_the_job_and_recordings_to_their_files(
        spec: dict[str, Any]) -> None:
    paths = spec["paths"]
    ids = {op["operationId"] for _, _, op in operations(spec)}
    for start in (("/api/background", "post"), ("/api/recording/start", "post")):
        accepted = paths[start[0]][start[1]]["responses"]["202"]
        assert accepted["links"]["getJob"]["parameters"] == {"job_id": "$response.body#/id"}
        assert "Location" in accepted["headers"]
    listed = paths["/api/recordings"]["get"]["responses"]["200"]["links"]
    assert listed["downloadRecording"]["operationId"] == "downloadRecording"
    stopped = paths["/api/recording/stop"]["post"]["responses"]["200"]["links"]
    assert stopped["downloadRecording"]["parameters"] == {"name": "$response.body#/result/file"}
    for _, _, op in operations(spec):  # every link goes to an operation that exists
        for response in op["responses"].values():
            for link in response.get("links", {}).values():
                assert link["operationId"] in ids, link


def test_a_bug_answers_500_in_the_error_shape(tmp_path: Any, firmware: Any) -> None:
    from svc_helpers import both_ok, sim_app, wait_for

    app = sim_app(tmp_path, firmware)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_for(client, both_ok)
        service = app.state.service
        service.uptime_s = lambda: 1 / 0  # a bug in the health route (only it reads this)
        response = client.get("/api/health")
    assert response.status_code == 500
    assert response.json() == {"error": "internal", "detail": "internal error "
                               "(ZeroDivisionError); the server log has the details"}
