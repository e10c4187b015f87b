"""The viser server, composed with the security guard: exact host/port, origin check, no share URL.

viser silently moves to the next free port when the requested one is taken; a lab app must not
(the printed URL and the allowed origins would be wrong), so :func:`open_server` checks the port
first and again after viser bound, and raises :class:`PortInUseError` with a fix.

Malformed HTTP requests (two ``Host`` headers, a repeated ``Origin`` or handshake header) are
answered ``400 Bad Request`` before viser or the origin guard sees them: viser has no hook for
that, so :func:`open_server` gives the websockets server viser starts a ``process_request`` that
checks :func:`~jerboa_lab.webui.security.malformed_request` first and then calls viser's own.
"""

from __future__ import annotations

import contextlib
import http
import logging
import socket
import threading
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from jerboa_lab.errors import ConfigError
from jerboa_lab.webui.security import (
    ConnectionGuard,
    allowed_hosts,
    malformed_request,
    new_token,
)

log = logging.getLogger(__name__)

# A page update racing the server's shutdown (Ctrl-C, --duration) queues a message viser can no
# longer deliver; it says so with a UserWarning in the user's terminal. Nothing is lost that a
# closed page could show, so the lab's terminal stays quiet.
warnings.filterwarnings("ignore", message="Queued a GuiUpdateMessage on a closed connection")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


class PortInUseError(ConfigError):
    """The requested port is taken (viser would silently pick another one)."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        super().__init__(
            f"port {port} on {host} is already in use (another dashboard?): stop it, or pass "
            f"--port {port + 1}"
        )


def port_free(host: str, port: int) -> bool:
    """True if a TCP listener could bind ``host:port`` right now."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with contextlib.closing(socket.socket(family, socket.SOCK_STREAM)) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = DEFAULT_HOST) -> int:
    """A currently free port (for tests and benchmarks)."""
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class WebServer:
    """A running viser server with its guard and control token."""

    viser: Any
    guard: ConnectionGuard
    token: str
    host: str
    port: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def url(self) -> str:
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}"

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.viser.stop()


_SERVE_PATCH = threading.Lock()


def _checked(inner: Callable[..., Any] | None, stats: dict[str, int]) -> Callable[..., Any]:
    """A websockets ``process_request`` answering malformed requests 400, then ``inner``."""

    def process_request(connection: Any, request: Any) -> Any:
        why = malformed_request(request.headers)
        if why is not None:
            stats["bad_requests"] = stats.get("bad_requests", 0) + 1
            return connection.respond(http.HTTPStatus.BAD_REQUEST, f"Bad request: {why}\n")
        return inner(connection, request) if inner is not None else None

    return process_request


@contextlib.contextmanager
def _requests_checked(stats: dict[str, int]) -> Iterator[None]:
    """While viser starts its websockets server, hand it our request check (viser has no hook)."""
    import websockets.asyncio.server as wss

    real = wss.serve

    class checked_serve(real):  # type: ignore[misc, valid-type]
        def __init__(self, *a: Any, process_request: Any = None, **kw: Any) -> None:
            stats["installed"] = 1
            super().__init__(*a, process_request=_checked(process_request, stats), **kw)

    with _SERVE_PATCH:
        wss.serve = checked_serve  # type: ignore[misc]
        try:
            yield
        finally:
            wss.serve = real  # type: ignore[misc]


def check_address(host: str, port: int) -> None:
    """Refuse a port out of range or already taken, before anything is started or written (the
    commands check it before they create a recording, so a refused port leaves no file)."""
    if not 0 < port < 65536:
        raise ConfigError(f"--port {port}: choose a port between 1 and 65535")
    if not port_free(host, port):
        raise PortInUseError(host, port)


def open_server(
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    *,
    token: str | None = None,
    label: str = "Jerboa Lab",
    allow_hosts: tuple[str, ...] = (),
) -> WebServer:
    """Start viser on exactly ``host:port`` with the origin guard installed and sharing blocked."""
    import viser

    check_address(host, port)
    stats: dict[str, int] = {}
    try:
        with _requests_checked(stats):
            srv = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    except OSError as e:
        raise ConfigError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    if srv.get_port() != port:  # lost a race: viser moved on
        srv.stop()
        raise PortInUseError(host, port)
    if not stats.get("installed"):
        log.warning(
            "this viser version starts its server differently: malformed requests get no 400"
        )
    try:
        guard = ConnectionGuard(srv, allowed_hosts(host, port, allow_hosts)).install()
    except BaseException:
        srv.stop()
        raise
    return WebServer(srv, guard, token or new_token(), host, port, extra={"requests": stats})


class _Capture:
    """Stands in for a message buffer's ``push`` while a batch is built (see :func:`one_batch`)."""

    def __init__(self, buffer: Any) -> None:
        self.buffer = buffer
        self.pending: list[Any] = []
        self.lock = threading.Lock()
        self.open = True

    def push(self, message: Any) -> None:
        with self.lock:
            if self.open:
                self.pending.append(message)
                return
        type(self.buffer).push(self.buffer, message)  # a push racing the end: straight through


@contextlib.contextmanager
def one_batch(server: Any) -> Iterator[None]:
    """The messages queued in this block reach every page as one batch, held back only while
    they are handed over.

    ``server.atomic()`` alone holds back *all* sending to every page for as long as the block
    runs: viser's sender polls, and sends only while no atomic block is open. A page update
    spends most of its time computing what to send, so the sender was held about a third of the
    time (34 %, ``bench/sender_hold.py``; 3.5 % with this) and a page that had just connected
    waited for its first state. Here the messages are collected while the block runs and pushed
    at its end inside a short atomic block. A message another thread queues meanwhile joins the
    batch, in order. One thread at a time builds a batch (the dashboard's update loop)."""
    ws = server._websock_server
    buffer = ws.get_message_buffer()
    cap = _Capture(buffer)
    buffer.push = cap.push  # the instance attribute shadows the method while the batch is built
    try:
        yield
    finally:
        with server.atomic(), cap.lock:
            cap.open = False
            for message in cap.pending:
                type(buffer).push(buffer, message)
        with contextlib.suppress(AttributeError):
            del buffer.push
