"""Connection guards for the viser server: origin checking, the share-URL lockout, tokens.

viser 1.1 accepts a WebSocket from any web page's origin and has no authentication, so a page on
any site the lab's browser visits could connect to ``ws://127.0.0.1:8080`` and click our buttons.
:class:`ConnectionGuard` closes (code 1008) every connection whose ``Origin`` (or ``Host``) header
is not this server's own address, before viser reads a single message from it, and remembers which
connections passed so the control path can refuse anything from the others as a second line.
It also removes viser's handler for client "share URL" requests (which would open a public tunnel
to the robot) and hides the share button.
"""

from __future__ import annotations

import secrets
import threading
from collections.abc import Iterable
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
    """True when ``origin`` (an Origin header) is ``http(s)://`` one of ``hosts``.

    A missing or ``null`` Origin is refused: browsers always send one on a WebSocket, and a
    sandboxed or file:// page sends ``null``.
    """
    if not origin or origin.strip().lower() == "null":
        return False
    try:
        u = urlsplit(origin.strip())
        if u.scheme not in ("http", "https") or not u.hostname:
            return False
        port = u.port or (443 if u.scheme == "https" else 80)
    except ValueError:
        return False
    name = u.hostname.lower()
    return _host_port(name, port).lower() in hosts


def host_allowed(host_header: str | None, hosts: frozenset[str]) -> bool:
    """DNS-rebinding guard: the Host header must also name this server."""
    return bool(host_header) and host_header.strip().lower() in hosts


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
        origin = headers.get("Origin") if headers is not None else None
        host = headers.get("Host") if headers is not None else None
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
