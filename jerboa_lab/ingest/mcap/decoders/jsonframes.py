"""JSON messages: CAN frames (a block's messages parsed with one ``json.loads``) and mapped signals."""

from __future__ import annotations

import json
from typing import Any

from jerboa_lab.ingest.mcap.decoders.framedicts import ID_KEYS, first_of, frames_from_dicts
from jerboa_lab.ingest.mcap.scan import ChannelRec, MessageBlock, SchemaRec
from jerboa_lab.model.frames import FrameBatch

ENCODING = "json"


def looks_like_json_frame(obj: Any) -> bool:
    return isinstance(obj, dict) and first_of(obj, ID_KEYS) is not None and "data" in obj


def json_batch(blk: MessageBlock) -> list[Any]:
    """All payloads of a block as JSON values, in one ``json.loads`` call when possible."""
    payloads = blk.payloads()
    try:
        return json.loads(b"[" + b",".join(payloads) + b"]")
    except ValueError:
        out = []
        for p in payloads:
            try:
                out.append(json.loads(p))
            except ValueError:
                out.append(None)
        return out


class JsonFrameDecoder:
    """``{"timestamp", "id", "data", ...}`` messages of one channel to frames."""

    role = "json-frame"

    def __init__(self, topic: str):
        self.topic = topic

    def __call__(self, blk: MessageBlock, problems: list[str]) -> FrameBatch:
        return frames_from_dicts(json_batch(blk), blk, self.topic, problems)[0]


def frame_decoder(
    channel: ChannelRec, schema: SchemaRec | None, sample: bytes
) -> JsonFrameDecoder | None:
    """A frame decoder when the channel's first message looks like a JSON CAN frame."""
    try:
        obj = json.loads(sample)
    except ValueError:
        return None
    return JsonFrameDecoder(channel.topic) if looks_like_json_frame(obj) else None


def message_decoder(schema: SchemaRec | None) -> Any:
    """Messages as JSON values (None where one does not parse), a block at a time."""
    return json_batch
