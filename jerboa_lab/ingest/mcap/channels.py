"""The recording format's channels: topics, schema names and encodings, the event JSON schema."""

from __future__ import annotations

FORMAT_VERSION = "1"
FRAMES_TOPIC = "/jerboa/can/frames"
EVENTS_TOPIC = "/jerboa/events"
DECODED_PREFIX = "/jerboa/decoded/"
TABLES_PREFIX = "/jerboa/tables/"
FOXGLOVE_PREFIX = (
    "/jerboa/foxglove/"  # view channels (jerboa_lab.exports.foxglove): never read back
)
EVENT_SCHEMA = "jerboa.Event"
TABLE_SCHEMA = "jerboa.ArrowTable"
TABLE_ENCODING = "arrow-ipc-stream"

EVENT_JSONSCHEMA = {
    "title": "jerboa.Event",
    "description": "Experiment event: GainSet, GainAck, EStop, trial markers, notes",
    "type": "object",
    "properties": {
        "t_unix_s": {"type": "number", "description": "event time, Unix seconds"},
        "kind": {
            "type": "string",
            "description": "GainSet, GainAck, EStop, TrialStart, TrialEnd, Note, ...",
        },
        "data": {"type": "object", "description": "kind-specific fields, SI units"},
    },
    "required": ["t_unix_s", "kind", "data"],
}
