"""One decoder per message encoding, looked up by encoding name (as ``mcap``'s DecoderFactory).

Each encoding module offers two factories, registered here under its MCAP message encoding:

- ``frame_decoder(channel, schema, sample)`` returns a :class:`FrameDecoder` (a callable
  ``(block, problems) -> FrameBatch`` with a ``role`` naming what it reads) when the channel
  carries CAN frames, else None. ``sample`` is the channel's first message, for encodings
  without a schema (JSON). A schema that does not parse raises ValueError, KeyError or
  UnicodeDecodeError; the reader reports it and ignores the channel.
- ``message_decoder(schema)`` returns a callable ``block -> list[dict | None]`` (decoded
  messages, None where one does not decode) for mapped signals, or None.

Decoders work on whole :class:`~jerboa_lab.ingest.mcap.scan.MessageBlock` s (a chunk's messages
of one channel), not one message at a time: that is what keeps third-party files at a fraction
of ``mcap``'s own iteration time (docs/benchmarks.md). Why these are ours and not
mcap-ros2-support / mcap-protobuf-support: docs/recording-format.md, "Decoders".
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from jerboa_lab.ingest.mcap.decoders import cdr, frameblock, jsonframes, protobuf
from jerboa_lab.ingest.mcap.scan import ChannelRec, MessageBlock, SchemaRec
from jerboa_lab.model.frames import FrameBatch


class FrameDecoder(Protocol):
    """Decodes one channel's messages of one block into frames, appending what went wrong."""

    role: str

    def __call__(self, blk: MessageBlock, problems: list[str]) -> FrameBatch: ...


FrameDecoderFactory = Callable[[ChannelRec, "SchemaRec | None", bytes], "FrameDecoder | None"]
MessageDecoder = Callable[[MessageBlock], list[Any]]
MessageDecoderFactory = Callable[["SchemaRec | None"], "MessageDecoder | None"]

FRAME_DECODERS: dict[str, FrameDecoderFactory] = {
    frameblock.FRAME_BLOCK_ENCODING: frameblock.frame_decoder,
    cdr.ENCODING: cdr.frame_decoder,
    jsonframes.ENCODING: jsonframes.frame_decoder,
    protobuf.ENCODING: protobuf.frame_decoder,
}
"""Message encoding -> factory of CAN frame decoders."""

MESSAGE_DECODERS: dict[str, MessageDecoderFactory] = {
    cdr.ENCODING: cdr.message_decoder,
    jsonframes.ENCODING: jsonframes.message_decoder,
    protobuf.ENCODING: protobuf.message_decoder,
}
"""Message encoding -> factory of dict decoders, for signals picked by a mapping file."""

SCHEMA_ERRORS = (ValueError, KeyError, UnicodeDecodeError)
"""What a factory raises for a schema it cannot read."""


def frame_decoder(
    channel: ChannelRec, schema: SchemaRec | None, sample: bytes
) -> FrameDecoder | None:
    """The frame decoder for a channel, from its message encoding; None if it holds no frames."""
    factory = FRAME_DECODERS.get(channel.message_encoding)
    return None if factory is None else factory(channel, schema, sample)


def message_decoder(channel: ChannelRec, schema: SchemaRec | None) -> MessageDecoder | None:
    """The dict decoder for a channel's messages, from its message encoding; None if unsupported."""
    factory = MESSAGE_DECODERS.get(channel.message_encoding)
    return None if factory is None else factory(schema)
