"""A small socketcand server: the simulated robot's bus over TCP, for other processes.

python-can's ``virtual`` bus only links buses inside one process, and this machine has no vcan,
so the simulator serves its bus the way a socketcand daemon next to a real robot would. Any
python-can program connects with ``can.Bus(interface="socketcand", host="127.0.0.1",
port=29536, channel="can0")`` and then receives every frame and can send frames.

The protocol is socketcand's ASCII one (see linux-can/socketcand ``doc/protocol.md``), the part
python-can's client speaks:

    server: < hi >                          on connect
    client: < open can0 >     server: < ok >
    client: < rawmode >       server: < ok >, then streams  < frame 110 1765000000.123456 0A0B >
    client: < send 140 8 0 1 0 0 0 0 80 3f >   a frame for the bus (ID, DLC, bytes in hex)
    client: < echo >          server: < echo >
    client: < bcmode >        server: < ok >   (stops the stream; BCM jobs are not supported)

python-can's client reads each handshake reply with one ``recv`` and compares it exactly, so the
stream starts a short ``settle_s`` after ``< ok >`` (frames glued to the ``< ok >`` would fail
its handshake); frames of that moment are queued, not lost. Frames a client sends go to the robot (``on_frames``) and to the other clients,
not back to the sender, like a CAN socket without own-message loopback.

Binds to loopback only unless ``allow_remote=True`` is passed explicitly: anyone who can reach
the port can arm the robot and change its gains.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from jerboa_lab.errors import SafetyError, SourceError
from jerboa_lab.model.frames import FrameBatch, FrameFlags

log = logging.getLogger(__name__)

DEFAULT_PORT = 29536
FRAME_TEXT_WIDTH = 64  # longest element (extended ID, 8 bytes) is 53; 1024 = 16 * 64
_HEX = np.array([f"{i:02X}" for i in range(256)], dtype=object)
_SOCKET_TIMEOUT_S = 5.0  # a client that takes nothing for this long is dropped
_MAX_QUEUED_CHUNKS = 2000  # per client; ~4 s of 500 Hz ticks before frames are dropped


def format_frames(frames: FrameBatch, *, width: int = FRAME_TEXT_WIDTH) -> bytes:
    """``< frame ID SECS.USECS HEXDATA >`` for every frame, concatenated (one write per batch).

    Each element is left-padded with spaces to ``width`` bytes (0: none). Parsers skip text
    between elements; the padding keeps python-can's client, which reads 1024 bytes at a time and
    warns about every element split across two reads, on element boundaries.
    """
    n = len(frames)
    if n == 0:
        return b""
    t = np.asarray(frames.t, np.float64)
    usec_total = np.rint(t * 1e6).astype(np.int64)
    secs, usecs = np.divmod(usec_total, 1_000_000)
    ext = (frames.flags & FrameFlags.EXTENDED) != 0
    err = (frames.flags & FrameFlags.ERROR) != 0
    dlc = np.minimum(frames.dlc, 8).astype(np.int64)
    hexed = _HEX[frames.data]  # (N, 8) of 2-char strings
    parts = []
    ids = frames.arb_id.tolist()
    for i in range(n):
        if err[i]:
            parts.append(f"< error {ids[i] & 0x1FFFFFFF:08X} {secs[i]}.{usecs[i]:06d} >")
            continue
        idtxt = f"{ids[i] & 0x1FFFFFFF:08X}" if ext[i] else f"{ids[i] & 0x7FF:03X}"
        parts.append(f"< frame {idtxt} {secs[i]}.{usecs[i]:06d} {''.join(hexed[i, : dlc[i]])} >")
    if width:
        parts = [p.rjust(width) for p in parts]
    return "".join(parts).encode("ascii")


def parse_send(body: str) -> tuple[int, bool, bytes] | None:
    """``send ID DLC B0 ...`` (the text between ``<`` and ``>``) -> (id, extended, payload)."""
    parts = body.split()
    if len(parts) < 3 or parts[0] != "send":
        return None
    try:
        can_id = int(parts[1], 16)
        dlc = int(parts[2], 16)
        data = bytes(int(b, 16) for b in parts[3:])
    except ValueError:
        return None
    if not 0 <= dlc <= 8 or len(data) != dlc:
        return None
    ext = len(parts[1]) > 3 or can_id > 0x7FF
    if can_id > 0x1FFFFFFF:
        return None
    return can_id, ext, data


def check_bind_host(host: str, allow_remote: bool) -> None:
    """Refuse to listen beyond loopback unless explicitly allowed."""
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise SourceError(f"cannot resolve {host!r} to serve on: {e}") from None
    addrs = {info[4][0] for info in infos}
    remote = [a for a in addrs if not ipaddress.ip_address(a).is_loopback]
    if remote and not allow_remote:
        raise SafetyError(
            f"refusing to serve the robot's bus on {host} ({', '.join(sorted(remote))}): anyone "
            "reaching it could arm the robot; bind 127.0.0.1, or opt in explicitly"
        )


@dataclass
class _Client:
    sock: socket.socket
    peer: str
    state: str = "hello"  # hello -> opened (bcmode) -> raw
    stream_after: float = float("inf")
    # (is_frames, bytes); None ends the writer. Frames wait for stream_after, replies do not.
    out: queue.Queue[tuple[bool, bytes] | None] = field(
        default_factory=lambda: queue.Queue(_MAX_QUEUED_CHUNKS)
    )
    dropped_chunks: int = 0
    alive: bool = True
    threads: list[threading.Thread] = field(default_factory=list)


class SocketcandServer:
    """Serve one CAN bus over the socketcand protocol on a TCP port.

    ``publish(frames)`` streams frames to every client in raw mode; frames clients send arrive
    as FrameBatch objects through ``on_frames`` (called on a client's reader thread).
    ``channels`` limits the bus names a client may open (None: any name opens this bus).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        on_frames: Callable[[FrameBatch], None] | None = None,
        channels: tuple[str, ...] | None = None,
        allow_remote: bool = False,
        settle_s: float = 0.25,
    ) -> None:
        check_bind_host(host, allow_remote)
        self.host = host
        self.port = port
        self.on_frames = on_frames
        self.channels = channels
        self.settle_s = settle_s
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._listener: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self.frames_in = 0
        self.frames_out = 0

    # --------------------------------------------------------------------------- lifecycle
    def start(self) -> SocketcandServer:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
        except OSError as e:
            s.close()
            raise SourceError(f"cannot serve on {self.host}:{self.port}: {e.strerror}") from None
        s.listen(8)
        s.settimeout(0.2)
        self._listener = s
        self.port = s.getsockname()[1]
        self._accept_thread = threading.Thread(
            target=self._accept_loop, name="socketcand-accept", daemon=True
        )
        self._accept_thread.start()
        log.info("socketcand server on %s:%d", self.host, self.port)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
        if self._accept_thread is not None:
            self._accept_thread.join(timeout=2.0)
        with self._lock:
            clients = list(self._clients)
            self._clients.clear()
        for c in clients:
            self._drop_client(c)
        for c in clients:
            for th in c.threads:
                if th is not threading.current_thread():
                    th.join(timeout=2.0)

    def __enter__(self) -> SocketcandServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    @property
    def client_count(self) -> int:
        with self._lock:
            return len(self._clients)

    def streaming_clients(self) -> int:
        """Clients in raw mode whose stream has started."""
        now = time.monotonic()
        with self._lock:
            return sum(1 for c in self._clients if c.state == "raw" and now >= c.stream_after)

    # --------------------------------------------------------------------------- publishing
    def publish(self, frames: FrameBatch, *, exclude: _Client | None = None) -> None:
        """Send frames to every streaming client (formatted once, one write per client)."""
        if not len(frames):
            return
        with self._lock:
            targets = [
                c for c in self._clients if c is not exclude and c.state == "raw" and c.alive
            ]
        if not targets:
            return
        chunk = format_frames(frames)
        for c in targets:
            try:
                c.out.put_nowait((True, chunk))
                self.frames_out += len(frames)
            except queue.Full:
                c.dropped_chunks += 1
                if c.dropped_chunks == 1:
                    log.warning("socketcand client %s is not keeping up; dropping frames", c.peer)

    # --------------------------------------------------------------------------- internals
    def _accept_loop(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                sock, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(_SOCKET_TIMEOUT_S)
            c = _Client(sock, f"{addr[0]}:{addr[1]}")
            with self._lock:
                self._clients.append(c)
            r = threading.Thread(target=self._reader, args=(c,), name="socketcand-rd", daemon=True)
            w = threading.Thread(target=self._writer, args=(c,), name="socketcand-wr", daemon=True)
            c.threads = [r, w]
            w.start()
            c.out.put((False, b"< hi >"))
            r.start()

    def _drop_client(self, c: _Client) -> None:
        c.alive = False
        with self._lock:
            if c in self._clients:
                self._clients.remove(c)
        with contextlib.suppress(queue.Full):
            c.out.put_nowait(None)
        with contextlib.suppress(OSError):
            c.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            c.sock.close()

    def _writer(self, c: _Client) -> None:
        while c.alive:
            try:
                chunk = c.out.get(timeout=0.2)
            except queue.Empty:
                continue
            if chunk is None:
                break
            is_frames, data = chunk
            wait = c.stream_after - time.monotonic() if is_frames else 0.0
            if wait > 0 and self._stop.wait(wait):
                break
            try:
                c.sock.sendall(data)
            except TimeoutError:
                # sendall timed out part-way: the stream is corrupt for this client; drop it
                log.warning("socketcand client %s stalled; disconnecting", c.peer)
                self._drop_client(c)
                break
            except OSError:
                self._drop_client(c)
                break

    def _reply(self, c: _Client, text: str) -> None:
        with contextlib.suppress(queue.Full):
            c.out.put_nowait((False, text.encode("ascii")))

    def _reader(self, c: _Client) -> None:
        buf = ""
        while c.alive and not self._stop.is_set():
            try:
                data = c.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            buf += data.decode("ascii", errors="replace")
            frames: list[tuple[int, bool, bytes]] = []
            while True:
                start = buf.find("<")
                if start < 0:
                    buf = ""
                    break
                end = buf.find(">", start)
                if end < 0:
                    buf = buf[start:]
                    if len(buf) > 4096:  # garbage without a closing bracket
                        buf = ""
                    break
                cmd = buf[start + 1 : end].strip()
                buf = buf[end + 1 :]
                got = self._command(c, cmd)
                if got is not None:
                    frames.append(got)
            if frames:
                self._deliver(c, frames)
        self._drop_client(c)

    def _command(self, c: _Client, cmd: str) -> tuple[int, bool, bytes] | None:
        word = cmd.split(" ", 1)[0] if cmd else ""
        if word == "open":
            name = cmd[5:].strip()
            if self.channels is not None and name not in self.channels:
                self._reply(c, "< error could not open bus >")
            else:
                c.state = "opened"
                self._reply(c, "< ok >")
        elif c.state == "hello":
            self._reply(c, "< error open a bus first >")
        elif word == "rawmode":
            self._reply(c, "< ok >")  # queued before any frame: the stream follows the reply
            c.stream_after = time.monotonic() + self.settle_s
            c.state = "raw"
        elif word == "bcmode":
            c.state = "opened"
            self._reply(c, "< ok >")
        elif word == "echo":
            self._reply(c, "< echo >")
        elif word == "send":
            got = parse_send(cmd)
            if got is None:
                self._reply(c, "< error malformed send >")
            return got
        else:
            self._reply(c, f"< error unsupported command {word} >")
        return None

    def _deliver(self, c: _Client, frames: list[tuple[int, bool, bytes]]) -> None:
        now = time.time()
        n = len(frames)
        data = np.zeros((n, 8), np.uint8)
        for i, (_, _, payload) in enumerate(frames):
            data[i, : len(payload)] = np.frombuffer(payload, np.uint8)
        fb = FrameBatch(
            np.full(n, now),
            np.array([f[0] for f in frames], np.uint32),
            np.array([len(f[2]) for f in frames], np.uint8),
            data,
            np.array([FrameFlags.EXTENDED if f[1] else 0 for f in frames], np.uint8),
        )
        self.frames_in += n
        if self.on_frames is not None:
            try:
                self.on_frames(fb)
            except Exception:  # a bad callback must not kill the client's connection
                log.exception("socketcand on_frames callback failed")
        self.publish(fb, exclude=c)
