"""The viewer's guard (foreign origins, tokens, value-only GUI updates) and its bounded resources."""

from __future__ import annotations

import asyncio
import http.client
import time

import numpy as np
import pytest

from eco.viewer.demo_run import write_demo_run
from eco.viewer.guard import COOKIE, Policy, is_loopback
from eco.viewer.rundata import MAX_DESIGNS, RunView


# ---- the policy, request by request -------------------------------------------------------------------
def test_loopback_policy_refuses_foreign_origins_and_rebinding():
    policy = Policy("127.0.0.1", 8080)
    ok = {"Host": "127.0.0.1:8080", "Origin": "http://127.0.0.1:8080"}
    assert policy.refusal("/", ok, websocket=True) is None
    assert policy.refusal("/", {"Host": "localhost:8080", "Origin": "http://localhost:8080"}, websocket=True) is None
    assert policy.refusal("/", {"Host": "127.0.0.1:8080"}, websocket=True) is None  # no Origin: not a browser page
    assert "cross-origin" in policy.refusal("/", {**ok, "Origin": "https://evil.example"}, websocket=True)
    assert "cross-origin" in policy.refusal("/", {**ok, "Origin": "http://127.0.0.1:9999"}, websocket=True)
    assert "cross-origin" in policy.refusal("/", {**ok, "Origin": "null"}, websocket=True) or \
        "not a web page" in policy.refusal("/", {**ok, "Origin": "null"}, websocket=True)
    # DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 sends its own Host
    rebound = {"Host": "evil.example:8080", "Origin": "http://evil.example:8080"}
    assert "not a loopback address" in policy.refusal("/", rebound, websocket=True)
    assert "not a loopback address" in policy.refusal("/index.html", {"Host": "evil.example:8080"}, websocket=False)


def test_beyond_loopback_a_token_is_needed_by_url_or_cookie():
    policy = Policy("0.0.0.0", 8080, token="s3cret")
    page = {"Host": "lab.example:8080"}
    assert "token" in policy.refusal("/", page, websocket=False)
    assert policy.refusal("/?token=s3cret", page, websocket=False) is None
    assert "token" in policy.refusal("/?token=guess", page, websocket=False)
    ws = {**page, "Origin": "http://lab.example:8080", "Cookie": f"other=1; {COOKIE}=s3cret"}
    assert policy.refusal("/", ws, websocket=True) is None
    assert "token" in policy.refusal("/", {**ws, "Cookie": f"{COOKIE}=nope"}, websocket=True)
    assert "differs from the Host" in policy.refusal("/", {**ws, "Origin": "http://evil.example"}, websocket=True)
    assert is_loopback("::1") and is_loopback("[::1]") and not is_loopback("0.0.0.0")


# ---- a real server -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from eco.viewer.app import serve

    run = tmp_path_factory.mktemp("guard") / "run"
    write_demo_run(run, grid=16, generations=2, population=6)
    server, viewer = serve(str(run), "127.0.0.1", 0, poll_seconds=60.0)
    yield server, viewer
    viewer.close()
    server.stop()


def _handshake(port: int, origin: str | None, host: str | None = None):
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    headers = {"Host": host} if host else None
    try:
        with connect(f"ws://127.0.0.1:{port}/", origin=origin, subprotocols=[f"viser-v{viser.__version__}"],
                     additional_headers=headers, open_timeout=20) as ws:
            first = ws.recv(timeout=20)
            return 101, len(first)
    except InvalidStatus as err:
        return err.response.status_code, err.response.body.decode()


def test_a_foreign_page_cannot_open_the_websocket(served):
    server, _ = served
    port = server.get_port()
    status, body = _handshake(port, "https://evil.example")
    assert status == 403 and "cross-origin" in body
    status, received = _handshake(port, f"http://127.0.0.1:{port}")
    assert status == 101 and received > 0  # the page's own origin gets the scene


def test_a_rebound_host_name_gets_no_page(served):
    server, _ = served
    def get(host):
        conn = http.client.HTTPConnection("127.0.0.1", server.get_port(), timeout=20)
        conn.request("GET", "/", headers={"Host": host})
        response = conn.getresponse()
        return response.status, response.read()

    status, body = get(f"evil.example:{server.get_port()}")
    assert status == 403 and b"not a loopback address" in body
    assert get(f"127.0.0.1:{server.get_port()}")[0] == 200


def test_client_gui_updates_change_values_only(served):
    from viser import _messages

    server, viewer = served
    slider = viewer.design_slider
    callbacks = list(slider._impl.update_cb)
    disabled = slider.disabled
    interface = server.gui._websock_interface
    loop = server._websock_server._background_event_loop

    def send(updates):
        message = _messages.GuiUpdateMessage(slider._impl.uuid, updates)
        asyncio.run_coroutine_threadsafe(interface._handle_incoming_message(0, message), loop).result(timeout=20)

    send({"disabled": not disabled, "update_cb": [], "label": "pwned"})
    assert slider.disabled == disabled and slider.label == "Design" and slider._impl.update_cb == callbacks
    target = 1 if slider.value != 1 else 0
    send({"value": target, "visible": False})
    assert slider.value == target and slider.visible


def test_client_values_of_the_wrong_type_are_dropped_and_numbers_clamped(served):
    """A client's slider value "abc", None, [1] or NaN raised in viser's cast (three tracebacks in
    the viewer's log); 1e9, -1 and 1e308 were stored as they came."""
    from viser import _messages

    server, viewer = served
    interface = server.gui._websock_interface
    loop = server._websock_server._background_event_loop

    def send(handle, value):
        message = _messages.GuiUpdateMessage(handle._impl.uuid, {"value": value})
        asyncio.run_coroutine_threadsafe(interface._handle_incoming_message(0, message), loop).result(timeout=20)

    viewer.play.value = False  # the playback thread moves the frame slider
    time.sleep(0.5)
    for slider in (viewer.gen_slider, viewer.design_slider, viewer.frame_slider):
        before = slider.value
        for bad in ("abc", None, [1], {"a": 1}, True, float("nan"), float("inf")):
            send(slider, bad)  # raised (ValueError / TypeError) in viser's handler before
            assert slider.value == before and isinstance(slider.value, int)
        for far, end in ((1e9, slider.max), (-1, slider.min), (1e308, slider.max), (-1e308, slider.min)):
            send(slider, far)
            assert slider.value == end and isinstance(slider.value, int), (slider.label, far, slider.value)
        send(slider, slider.min + 0.4)  # the step grid: integer sliders get integers
        assert slider.value == slider.min
    checkbox = viewer.follow
    state = checkbox.value
    for bad in ("yes", 1, None, [True]):
        send(checkbox, bad)
        assert checkbox.value is state


def test_checked_value_unit_cases():
    from types import SimpleNamespace as NS

    from eco.viewer.guard import _DROP, checked_value

    slider = NS(value=0.5, props=NS(min=0.0, max=2.0, step=0.25))
    assert checked_value(slider, 1.3) == 1.25 and checked_value(slider, 9) == 2.0 and checked_value(slider, -3) == 0.0
    assert checked_value(slider, "1") is _DROP and checked_value(slider, float("nan")) is _DROP
    vector = NS(value=(1, 2), props=NS(min=(0, 0), max=(3, 4), step=1))
    assert checked_value(vector, [9, -9]) == (3, 0) and checked_value(vector, [1]) is _DROP
    assert checked_value(NS(value="x", props=None), 3) is _DROP and checked_value(NS(value="x", props=None), "y") == "y"


# ---- bounded resources ---------------------------------------------------------------------------------------
def test_an_absurd_generation_file_is_refused_with_a_note(tmp_path):
    run = tmp_path / "run"
    write_demo_run(run, grid=16, generations=2, population=6)
    path = run / "generations" / "gen_00001.npz"
    n = MAX_DESIGNS + 1
    np.savez_compressed(path, labels=np.zeros((n, 16, 16, 16), np.uint8), fitness=np.zeros(n))
    view = RunView(run)
    assert view.generation(1) is None
    assert any(f"{n} designs" in note and "not loaded" in note for note in view.notes())
    assert view.generation(0) is not None


def test_designs_are_compiled_only_when_asked_for(tmp_path):
    run = tmp_path / "run"
    write_demo_run(run, grid=16, generations=1, population=8)
    gen = RunView(run).generation(0)
    specs = gen.specs()
    assert len(specs) == 8 and specs.compiled == 0
    first = specs[3]
    assert specs.compiled == 1 and specs[3] is first and specs[-5] is first
    assert len(specs[:2]) == 2 and specs.compiled == 3


def test_the_generation_cache_is_bounded(tmp_path):
    run = tmp_path / "run"
    write_demo_run(run, grid=16, generations=6, population=8)
    one = RunView(run).generation(0).nbytes
    view = RunView(run, cache_bytes=int(2.5 * one))
    for g in range(6):
        assert view.generation(g) is not None
    assert len(view._cache) == 2 and view.cached_bytes <= 2.5 * one
    assert list(view._cache) == [4, 5]  # the most recently viewed
    view.generation(4)
    view.generation(0)
    assert list(view._cache) == [4, 0]


def test_the_viewer_compiles_at_most_the_designs_it_shows(tmp_path):
    from eco.viewer.app import serve

    run = tmp_path / "run"
    write_demo_run(run, grid=16, generations=1, population=12)
    server, viewer = serve(str(run), "127.0.0.1", 0, poll_seconds=60.0, max_designs=4)
    try:
        assert viewer.summary["designs"] == 4
        # the four drawn, and the selected design of the panel (the best, which may lie beyond them)
        assert viewer.view.generation(0).specs().compiled <= 4 + 1 < 12
    finally:
        viewer.close()
        server.stop()
