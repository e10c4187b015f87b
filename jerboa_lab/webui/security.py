"""Connection guards for the viser server: origin checking, the share-URL lockout, tokens.

viser 1.1 accepts a WebSocket from any web page's origin and has no authentication, so a page on
any site the lab's browser visits could connect to ``ws://127.0.0.1:8080`` and click our buttons.
:class:`ConnectionGuard` closes (code 1008) every connection whose ``Origin`` (or ``Host``) header
is not this server's own address, before viser reads a single message from it, and remembers which
connections passed so the control path can refuse anything from the others as a second line.
It also removes viser's handler for client "share URL" requests (which would open a public tunnel
to the robot) and hides the share button.

Also here: :func:`malformed_request`, the HTTP-level check that answers a malformed request (two
``Host`` headers, say) with 400 before any handshake, and :class:`RefusalBursts`, which counts
refused control attempts and turns a burst of them into one recorded event (a page clicking a
locked button 1,000 times is one incident, not 1,000 lines in the recording).
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def new_token() -> str:
    """A fresh control token (about 96 bits, URL-safe, easy to paste)."""
    return secrets.token_urlsafe(12)


def _host_port(host: str, port: int) -> str:
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"{host}:{port}"


def _own_addresses() -> set[str]:
    """This machine's name and addresses (for a server bound to every interface)."""
    import socket

    name = socket.gethostname()
    out = {name}
    try:
        for info in socket.getaddrinfo(name, None):
            out.add(str(info[4][0]))
    except OSError:
        pass
    return out


def allowed_hosts(host: str, port: int, extra: Iterable[str] = ()) -> frozenset[str]:
    """``host:port`` strings a browser may put in Host/Origin for this server.

    Loopback names for a loopback or wildcard bind; the bound address itself otherwise; for a
    wildcard bind (0.0.0.0, ::) also this machine's own name and addresses.
    """
    wildcard = host in ("0.0.0.0", "::")
    loop = host in ("127.0.0.1", "localhost", "::1")
    names = set(LOOPBACK_NAMES) if (loop or wildcard) else set()
    if wildcard:
        names |= _own_addresses()
    else:
        names.add(host)
    out = {_host_port(n, port).lower() for n in names}
    out |= {e.lower() for e in extra}
    return frozenset(out)


def origin_allowed(origin: str | None, hosts: frozenset[str]) -> bool:
    """True when ``origin`` (an Origin header) is exactly ``http://`` one of ``hosts``.

    Only ``http://``: the server speaks plain HTTP, so a page of this server has an
    ``http://`` origin; an ``https://`` origin naming our address is some other server's page
    (a TLS proxy would have to be declared with ``allow_hosts``, and still send ``http``).
    A missing or ``null`` Origin is refused: browsers always send one on a WebSocket, and a
    sandboxed or file:// page sends ``null``. A path, query or user part is refused too: a
    browser never sends one in an Origin.
    """
    if not origin or origin.strip().lower() == "null":
        return False
    try:
        u = urlsplit(origin.strip())
        if u.scheme != "http" or not u.hostname:
            return False
        if u.path or u.query or u.fragment or u.username is not None:
            return False
        port = u.port or 80
    except ValueError:
        return False
    name = u.hostname.lower()
    return _host_port(name, port).lower() in hosts


def host_allowed(host_header: str | None, hosts: frozenset[str]) -> bool:
    """DNS-rebinding guard: the Host header must also name this server."""
    return bool(host_header) and host_header.strip().lower() in hosts


SINGLE_HEADERS = (
    "Host",
    "Origin",
    "Upgrade",
    "Sec-WebSocket-Key",
    "Sec-WebSocket-Version",
)


def malformed_request(headers: Any) -> str | None:
    """Why an HTTP request is malformed (for a 400), or None.

    ``headers``: a websockets ``Headers`` (``get_all``). HTTP/1.1 requires exactly one
    ``Host``; the headers a WebSocket handshake or our origin check reads must not repeat
    (which of two Hosts would a check have seen?).
    """
    hosts = headers.get_all("Host")
    if len(hosts) != 1:
        return "a request must carry exactly one Host header" if hosts else "no Host header"
    for name in SINGLE_HEADERS[1:]:
        if len(headers.get_all(name)) > 1:
            return f"more than one {name} header"
    return None


def _one(headers: Any, name: str) -> str | None:
    """The header's value if it occurs exactly once, else None (never raises)."""
    if headers is None:
        return None
    try:
        values = headers.get_all(name)
    except Exception:
        return None
    return values[0] if len(values) == 1 else None


@dataclass
class _Burst:
    first_t: float  # wall clock, Unix s
    first_mono: float
    last_mono: float
    count: int = 0
    actions: Counter[str] = field(default_factory=Counter)
    why: Counter[str] = field(default_factory=Counter)
    clients: set[Any] = field(default_factory=set)

    def payload(self, last_t: float) -> dict[str, Any]:
        return {
            "t_unix": self.first_t,
            "count": self.count,
            "first_t_unix": self.first_t,
            "last_t_unix": last_t,
            "action": self.actions.most_common(1)[0][0],
            "why": self.why.most_common(1)[0][0],
            "actions": dict(self.actions),
            "reasons": dict(self.why),
            "clients": sorted(str(c) for c in self.clients),
        }


class RefusalBursts:
    """Counts refused control attempts; one record per burst of them.

    A burst is a run of refusals with gaps shorter than ``quiet_s``. :meth:`note` counts one;
    :meth:`ended` returns the record of a burst once ``quiet_s`` has passed since its last
    refusal (the control path's ticker asks), :meth:`flush` the open one (at close). ``total``
    counts every refusal ever. Thread-safe.
    """

    def __init__(self, quiet_s: float = 5.0, clock: Callable[[], float] = time.monotonic):
        self.quiet_s = quiet_s
        self._clock = clock
        self._lock = threading.Lock()
        self._burst: _Burst | None = None
        self._last_t = 0.0
        self.total = 0
        self.bursts = 0

    def note(self, action: str, why: str, client: Any = None) -> list[dict[str, Any]]:
        """Count one refusal; returns the record of a burst this one ended (if any)."""
        now, t = self._clock(), time.time()
        out: list[dict[str, Any]] = []
        with self._lock:
            b = self._burst
            if b is not None and now - b.last_mono >= self.quiet_s:
                out.append(b.payload(self._last_t))
                b = self._burst = None
            if b is None:
                b = self._burst = _Burst(first_t=t, first_mono=now, last_mono=now)
                self.bursts += 1
            b.count += 1
            b.last_mono = now
            b.actions[action] += 1
            b.why[why] += 1
            b.clients.add(client)
            self._last_t = t
            self.total += 1
        return out

    def ended(self) -> list[dict[str, Any]]:
        """The record of the open burst if it has been quiet for ``quiet_s``, else nothing."""
        with self._lock:
            b = self._burst
            if b is None or self._clock() - b.last_mono < self.quiet_s:
                return []
            self._burst = None
            return [b.payload(self._last_t)]

    def flush(self) -> list[dict[str, Any]]:
        """The record of the open burst, ended now (session closing)."""
        with self._lock:
            b, self._burst = self._burst, None
            return [b.payload(self._last_t)] if b is not None else []


class ConnectionGuard:
    """Origin/Host check on every WebSocket of a :class:`viser.ViserServer`, and share lockout."""

    def __init__(self, server: Any, hosts: frozenset[str]) -> None:
        self._server = server
        self.hosts = hosts
        self._trusted: set[int] = set()
        self._lock = threading.Lock()
        self.rejected: list[dict[str, Any]] = []
        self.share_requests = 0

    def install(self) -> ConnectionGuard:
        from viser import _messages

        ws = self._server._websock_server
        # Runs first among viser's own connect hooks, before the message consumer starts.
        ws._client_connect_cb.insert(0, self._on_connect)
        ws.on_client_disconnect(self._on_disconnect)
        for msg in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
            if msg in ws._incoming_handlers:
                ws.unregister_handler(msg)
        ws.register_handler(_messages.ShareUrlRequest, self._on_share_request)
        # Belt and braces: the server method that opens the tunnel refuses too.
        self._server.request_share_url = self._refuse_share_url
        self._server.gui.configure_theme(show_share_button=False, dark_mode=False)
        return self

    def is_trusted(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._trusted

    # -------------------------------------------------------------------------- hooks
    async def _on_connect(self, conn: Any) -> None:
        ws = self._server._websock_server
        raw = ws._live_connections.get(conn.client_id)
        headers = getattr(getattr(raw, "request", None), "headers", None)
        origin = _one(headers, "Origin")  # a repeated header counts as none: refused
        host = _one(headers, "Host")
        if origin_allowed(origin, self.hosts) and host_allowed(host, self.hosts):
            with self._lock:
                self._trusted.add(conn.client_id)
            return
        self.rejected.append({"client": conn.client_id, "origin": origin, "host": host})
        if raw is not None:
            await raw.close(1008, "origin not allowed")

    async def _on_disconnect(self, conn: Any) -> None:
        with self._lock:
            self._trusted.discard(conn.client_id)

    def _on_share_request(self, client_id: int, msg: Any) -> None:
        self.share_requests += 1

    def _refuse_share_url(self, *args: Any, **kwargs: Any) -> None:
        self.share_requests += 1
        return None
