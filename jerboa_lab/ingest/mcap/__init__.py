"""MCAP in Jerboa Lab: our recording format, any third-party MCAP in, recovery of damaged files.

Modules, lowest first (each imports only those above it):

- :mod:`.records`: MCAP wire constants (magic, opcodes, record layouts);
- :mod:`.scan`: the scanner, :func:`scan_mcap`: one linear, CRC-checked pass that recovers
  truncated and damaged files and hands out whole chunks as vectorised message blocks (why it is
  ours and not ``mcap.reader``: docs/recording-format.md);
- :mod:`.channels`: the recording format's topics, schema names, encodings;
- :mod:`.decoders`: one decoder per message encoding (our frame blocks, ROS 2 CDR, JSON,
  protobuf), registered by encoding name in ``FRAME_DECODERS`` / ``MESSAGE_DECODERS``;
- :mod:`.writer`: :class:`RecordingWriter`; :mod:`.recording`: :func:`read_recording`;
- :mod:`.reader`: :func:`read_mcap` for any MCAP; :mod:`.recover`: :func:`recover_mcap`.
"""

from __future__ import annotations

from jerboa_lab.ingest.mcap.channels import (
    DECODED_PREFIX,
    EVENTS_TOPIC,
    FORMAT_VERSION,
    FOXGLOVE_PREFIX,
    FRAMES_TOPIC,
    TABLES_PREFIX,
)
from jerboa_lab.ingest.mcap.decoders.frameblock import FRAME_BLOCK_ENCODING
from jerboa_lab.ingest.mcap.reader import ChannelSummary, McapResult, read_mcap
from jerboa_lab.ingest.mcap.recording import Event, Recording, read_recording
from jerboa_lab.ingest.mcap.records import MAGIC
from jerboa_lab.ingest.mcap.recover import RecoveryReport, recover_mcap
from jerboa_lab.ingest.mcap.scan import McapScan, MessageBlock, scan_mcap
from jerboa_lab.ingest.mcap.writer import RecordingWriter

__all__ = [
    "DECODED_PREFIX",
    "EVENTS_TOPIC",
    "FORMAT_VERSION",
    "FOXGLOVE_PREFIX",
    "FRAMES_TOPIC",
    "FRAME_BLOCK_ENCODING",
    "MAGIC",
    "TABLES_PREFIX",
    "ChannelSummary",
    "Event",
    "McapResult",
    "McapScan",
    "MessageBlock",
    "Recording",
    "RecordingWriter",
    "RecoveryReport",
    "read_mcap",
    "read_recording",
    "recover_mcap",
    "scan_mcap",
]
