"""Every endpoint, fed what its OpenAPI schema allows and what it does not (schemathesis): never a 5xx, and
every error a JSON body with a message."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode

from backend.app import create_app
from backend.settings import Settings
from tests.api_fixtures import ADMIN_TOKEN

# starlette's TestClient hands httpx an empty per-request cookie jar for some generated requests.
pytestmark = [
    pytest.mark.filterwarnings("ignore:Setting per-request cookies"),
    pytest.mark.filterwarnings("ignore:Use 'content=<...>' to upload raw bytes/text content"),
]
# The schema alone, without starting an app at collection (its lifespan would run beside pytest's imports).
SCHEMA = schemathesis.openapi.from_dict(create_app(Settings(demo_map=False)).openapi())
OPERATIONS = [result.ok() for result in SCHEMA.get_all_operations()]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from fastapi.testclient import TestClient

    data = tmp_path_factory.mktemp("fuzz")
    app = create_app(Settings(data_dir=data, demo_map=True, bootstrap_token=ADMIN_TOKEN))
    with TestClient(app, raise_server_exceptions=False, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}) as c:
        yield c


def send(client, case):
    kwargs = case.as_transport_kwargs()
    kwargs.pop("base_url", None)
    url = kwargs.pop("url")
    return client.request(
        kwargs.pop("method"),
        url.split("://", 1)[-1].split("/", 1)[-1].join(["/", ""]),
        **{
            k: v for k, v in kwargs.items() if k in ("headers", "params", "json", "content", "files", "data", "cookies")
        },
    )


@pytest.mark.parametrize("operation", OPERATIONS, ids=[f"{o.method.upper()} {o.path}" for o in OPERATIONS])
def test_no_input_makes_a_server_error(client, operation):
    strategy = st.one_of(
        operation.as_strategy(generation_mode=GenerationMode.POSITIVE),
        operation.as_strategy(generation_mode=GenerationMode.NEGATIVE),
    )

    @settings(max_examples=25, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
    @given(case=strategy)
    def check(case):
        response = send(client, case)
        assert response.status_code < 500, (case.as_curl_command(), response.text[:500])
        if response.status_code >= 400:
            assert response.json()["error"], response.text

    check()
