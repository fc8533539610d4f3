"""Who may talk to the viewer: same-origin websockets only, a token beyond loopback, value-only GUI updates.

viser serves its page and its websocket without checking the ``Origin`` header, so any web page
open in the user's browser could connect to a loopback-bound viewer and read the run; and a
client's ``GuiUpdateMessage`` may set any attribute of a GUI handle (its callbacks, ``disabled``)
for every viewer. This module closes both, without changing viser:

- ``guarded_server(host, port, **kwargs)`` builds the ``viser.ViserServer`` while its websocket
  server's handshake hook (websockets' ``process_request``) is wrapped by ``Policy.refusal``:
  every HTTP request and websocket handshake is checked before viser sees it, and a refused one
  gets 403 and a one-line reason (no data is sent).
- Bound to loopback: the ``Host`` header must name a loopback address (a DNS-rebinding page
  names its own host), and a websocket's ``Origin``, when present (browsers always send it), must
  be a loopback origin on the same port.
- Bound beyond loopback: a token (``secrets.token_urlsafe``, printed in the URL at start) is
  required: ``?token=`` on the page URL, which answers with a ``SameSite=Strict`` HttpOnly cookie
  that the page's own websocket then carries; the ``Origin`` must equal the ``Host`` (same origin).
- ``values_only(server)``: client GUI updates keep only ``value`` (what a slider, checkbox or
  button sends); anything else in the message is dropped.

viser and websockets are imported only when a server is built.
"""

from __future__ import annotations

import contextlib
import hmac
import ipaddress
import math
import secrets
import threading
import urllib.parse
from typing import Any

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
COOKIE = "eco_view_token"
_BUILD_LOCK = threading.Lock()


def is_loopback(host: str) -> bool:
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _split_host(value: str) -> tuple[str, int | None]:
    """"name:port" / "[::1]:port" / "name" -> (name, port)."""
    value = value.strip()
    if value.startswith("["):
        name, _, rest = value[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    elif value.count(":") == 1:
        name, port = value.split(":")
    else:
        name, port = value, ""
    return name.lower(), int(port) if port.isdigit() else None


class Policy:
    """The checks of one server: ``host`` it is bound to, its ``port``, ``token`` (None on loopback)."""

    def __init__(self, host: str, port: int | None = None, token: str | None = None):
        self.host, self.port, self.token = host, port, token
        self.loopback = is_loopback(host)

    def refusal(self, path: str, headers: Any, websocket: bool) -> str | None:
        """Why this request is refused (one line), or None. ``headers``: a mapping with ``.get``."""
        host_header = headers.get("Host") or ""
        name, port = _split_host(host_header)
        if self.port is not None and port is not None and port != self.port:
            return f"Host header {host_header!r} names another port than this viewer's {self.port}"
        if self.loopback and not is_loopback(name):
            return (f"Host header {host_header!r} is not a loopback address; this viewer is bound to {self.host} "
                    "(open it as http://127.0.0.1:PORT/)")
        origin = headers.get("Origin")
        if websocket and origin is not None:
            parsed = urllib.parse.urlsplit(origin)
            oname, oport = _split_host(parsed.netloc)
            if parsed.scheme not in ("http", "https"):
                return f"websocket Origin {origin!r} is not a web page of this viewer"
            if self.loopback:
                if not is_loopback(oname) or (oport is not None and port is not None and oport != port):
                    return f"websocket Origin {origin!r} is not this viewer's page (cross-origin connections are refused)"
            elif parsed.netloc.lower() != host_header.lower():
                return f"websocket Origin {origin!r} differs from the Host {host_header!r} (cross-origin connections are refused)"
        if self.token is not None and not self.has_token(path, headers):
            return "this viewer needs its token: open the URL with ?token=... that python -m eco.view printed"
        return None

    def has_token(self, path: str, headers: Any) -> bool:
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query)
        given = query.get("token", [None])[0]
        if given is None:
            cookies = {}
            for part in (headers.get("Cookie") or "").split(";"):
                key, _, value = part.strip().partition("=")
                cookies[key] = value
            given = cookies.get(COOKIE)
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def token_in_query(self, path: str) -> bool:
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query)
        return self.token is not None and hmac.compare_digest(query.get("token", [""])[0].encode(), self.token.encode())


@contextlib.contextmanager
def _wrapped_serve(policy: Policy):
    """While viser starts, make websockets' ``serve`` check every request with ``policy`` first."""
    import websockets.asyncio.server as ws_server
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    original = ws_server.serve

    def serve(handler, host=None, port=None, *args, process_request=None, **kwargs):
        def checked(connection, request):
            websocket = (request.headers.get("Upgrade") or "").lower() == "websocket"
            why = policy.refusal(request.path, request.headers, websocket)
            if why is not None:
                body = (why + "\n").encode()
                return Response(403, "Forbidden", Headers({"Content-Type": "text/plain; charset=utf-8",
                                                           "Content-Length": str(len(body))}), body)
            response = process_request(connection, request) if process_request is not None else None
            if response is not None and policy.token_in_query(request.path):
                response.headers["Set-Cookie"] = f"{COOKIE}={policy.token}; HttpOnly; SameSite=Strict; Path=/"
            return response

        return original(handler, host, port, *args, process_request=checked, **kwargs)

    ws_server.serve = serve
    try:
        yield
    finally:
        ws_server.serve = original


def guarded_server(host: str, port: int, **kwargs):
    """A started ``viser.ViserServer`` whose requests ``Policy`` checks; returns (server, token).

    ``token`` is None when bound to loopback, else the token the URL must carry."""
    import viser

    token = None if is_loopback(host) else secrets.token_urlsafe(18)
    policy = Policy(host, None, token)
    with _BUILD_LOCK, _wrapped_serve(policy):
        server = viser.ViserServer(host=host, port=port, **kwargs)
    policy.port = server.get_port()
    values_only(server)
    server.eco_policy = policy
    return server, token


def _number(value: Any, like: Any, props: Any, index: int | None = None) -> Any:
    """``value`` as a number of ``like``'s type, clamped to the input's ``min``/``max`` and put on
    its ``step`` grid; ``_DROP`` when it is not a finite number (a string, a bool, None, NaN)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return _DROP

    def bound(name: str) -> float | None:
        b = getattr(props, name, None)
        if isinstance(b, (tuple, list)):
            b = b[index] if index is not None and index < len(b) else None
        return float(b) if isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) else None

    lo, hi, step = bound("min"), bound("max"), bound("step")
    value = float(value)
    if lo is not None:
        value = max(lo, value)
    if hi is not None:
        value = min(hi, value)
    if step is not None and step > 0 and lo is not None:
        value = lo + round((value - lo) / step) * step
        value = min(hi, value) if hi is not None else value
    return int(round(value)) if isinstance(like, int) else value


_DROP = object()


def checked_value(state: Any, value: Any) -> Any:
    """What a client's ``value`` for the GUI input ``state`` (a viser handle's ``_impl``) may be
    stored as: a bool for a checkbox or button, a finite number clamped to a slider's or number
    field's range (and step), a string for a text input, a tuple of such of the same length;
    ``_DROP`` for anything else (the update is ignored, as if never sent)."""
    current = state.value
    props = getattr(state, "props", None)
    if isinstance(current, bool):
        return value if isinstance(value, bool) else _DROP
    if isinstance(current, (int, float)):
        return _number(value, current, props)
    if isinstance(current, str):
        return value if isinstance(value, str) and len(value) <= 10_000 else _DROP
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(current):
            return _DROP
        items = tuple(_number(v, c, props, i) if isinstance(c, (int, float)) and not isinstance(c, bool)
                      else (v if type(v) is type(c) else _DROP) for i, (v, c) in enumerate(zip(value, current)))
        return _DROP if any(item is _DROP for item in items) else items
    return _DROP


def values_only(server) -> None:
    """Client GUI updates may change a handle's ``value`` only (not its callbacks, label, disabled...),
    and only to a value of the input's type within its range (``checked_value``: a wrong type is
    dropped, an out-of-range number clamped), so that no client value reaches viser's casts (which
    raised in its log) or the viewer's callbacks unchecked."""
    from viser import _messages

    interface = server.gui._websock_interface
    inputs = server.gui._gui_input_handle_from_uuid
    handlers = interface._incoming_handlers.get(_messages.GuiUpdateMessage, [])
    for i, handler in enumerate(list(handlers)):
        if getattr(handler, "_eco_values_only", False):
            continue

        async def filtered(client_id, message, _handler=handler):
            if not isinstance(message.updates, dict) or "value" not in message.updates:
                return
            handle = inputs.get(message.uuid)
            if handle is None:
                return
            sent = message.updates["value"]
            value = checked_value(handle._impl, sent)
            if value is _DROP:
                return
            result = await _handler(client_id, _messages.GuiUpdateMessage(message.uuid, {"value": value}))
            if type(value) is not type(sent) or value != sent:  # clamped: the sender's page shows what is stored
                interface.queue_message(_messages.GuiUpdateMessage(message.uuid, {"value": handle._impl.value}))
            return result

        filtered._eco_values_only = True
        handlers[i] = filtered
