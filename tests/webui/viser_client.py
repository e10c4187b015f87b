"""A raw viser 1.1 protocol client (no browser), to attack the server the way a hostile page could.

Server -> client frames: [u64 raw size][u64 compressed size][zstd msgpack {"messages": [...]}]
[binary buffers]; client -> server: plain msgpack of a message's serializable dict.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import msgspec.msgpack
import viser
import zstandard
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect


class RawViserClient:
    def __init__(self, host: str, port: int, *, origin: str | None, host_header: str | None = None):
        headers = {"Host": host_header} if host_header else None
        self.ws = connect(
            f"ws://{host}:{port}",
            origin=origin,  # type: ignore[arg-type]
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            additional_headers=headers,
            open_timeout=5,
        )
        self.messages: list[dict[str, Any]] = []
        self.closed: ConnectionClosed | None = None
        self._dctx = zstandard.ZstdDecompressor()

    def send(self, msg: _messages.Message) -> None:
        try:
            self.ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
        except ConnectionClosed as e:
            self.closed = e

    def hello(self) -> None:
        """The first camera message, after which viser treats the connection as a client."""
        self.send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(0.0, -2.0, 0.5),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=600,
                image_width=800,
                look_at=(0.0, 0.0, 0.0),
                up_direction=(0.0, 0.0, 1.0),
            )
        )

    def pump(self, seconds: float) -> list[dict[str, Any]]:
        """Receive for ``seconds``; return the messages decoded (also kept in .messages)."""
        out = []
        end = time.monotonic() + seconds
        while self.closed is None:
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                raw = self.ws.recv(timeout=left)
            except TimeoutError:
                break
            except ConnectionClosed as e:
                self.closed = e
                break
            assert isinstance(raw, bytes)
            n_raw = int.from_bytes(raw[0:8], "little")
            n_c = int.from_bytes(raw[8:16], "little")
            inner = self._dctx.decompress(raw[16 : 16 + n_c], max_output_size=n_raw)
            out.extend(msgspec.msgpack.decode(inner)["messages"])
        self.messages.extend(out)
        return out

    def find(self, type_name: str, label: str | None = None) -> list[dict[str, Any]]:
        return [
            m
            for m in self.messages
            if m.get("type") == type_name
            and (label is None or (m.get("props") or {}).get("label") == label)
        ]

    def uuid_of(self, type_name: str, label: str) -> str:
        found = self.find(type_name, label)
        assert found, f"no {type_name} labelled {label!r} among {len(self.messages)} messages"
        return found[-1]["uuid"]

    def click(self, uuid: str) -> None:
        self.send(_messages.GuiUpdateMessage(uuid=uuid, updates={"value": True}))

    def set_value(self, uuid: str, value: Any) -> None:
        self.send(_messages.GuiUpdateMessage(uuid=uuid, updates={"value": value}))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ws.close()
