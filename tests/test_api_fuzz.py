"""Every endpoint, fed what its OpenAPI schema allows and what it does not (schemathesis): never a 5xx, every
error a JSON body with a message, and every answer what the schema documents (all of schemathesis's checks)."""

from __future__ import annotations

import contextlib

import httpx
import msgspec
import pytest
import schemathesis
import viser
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from starlette.websockets import WebSocketDisconnect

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
        # and every check schemathesis has (--checks all): documented status codes, content types, headers and
        # bodies, invalid data rejected and valid data accepted
        with contextlib.suppress(httpx.RequestNotRead):  # a check re-reading a streamed upload: the test client's
            case.validate_response(response)

    check()


FRAMES = st.one_of(
    st.binary(max_size=512).map(lambda b: ("bytes", b)),
    st.text(max_size=256).map(lambda t: ("text", t)),
    st.dictionaries(
        st.sampled_from(["type", "uuid", "updates", "event_type", "ray_origin"]), st.none() | st.text()
    ).map(lambda d: ("bytes", msgspec.msgpack.encode(d))),
)
"""What a hostile client sends on a WebSocket: junk bytes, text, msgpack maps shaped like viser's messages."""


@pytest.mark.parametrize("path", ["/api/v1/viewer/events", "/api/v1/missions/1/stream", "/viser"])
def test_no_websocket_frame_makes_a_server_error(client, path):
    """The WebSocket paths are not in the OpenAPI schema: fed random frames, each connection either carries
    on or closes cleanly, and the server keeps answering."""
    protocol = [f"viser-v{viser.__version__}"] if path == "/viser" else []

    @settings(max_examples=25, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
    @given(frames=st.lists(FRAMES, min_size=1, max_size=8))
    def check(frames):
        try:
            with client.websocket_connect(path, subprotocols=protocol) as ws:
                for kind, data in frames:
                    ws.send_bytes(data) if kind == "bytes" else ws.send_text(data)
        except WebSocketDisconnect as closed:
            assert closed.code in (1000, 1008, 4404), closed  # a clean close, or "no such mission"
        assert client.get("/api/v1/health").status_code == 200

    check()
