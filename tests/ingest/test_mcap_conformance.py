"""The MCAP conformance suite (foxglove/mcap tests/conformance): every file yields exactly its records.

Each ``X.mcap`` has an ``X.json`` listing the records a reader must produce. We compare the
schemas, channels, messages (in order, every field), attachments, metadata and statistics that
our scanner finds, and require no problems. Our own writer's files must read in the official
mcap reader with CRC validation (checked in test_mcap_format.py) and in ours.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.ingest.mcap import read_mcap, scan_mcap
from tests.conftest import TESTDATA

SUITE = TESTDATA / "mcap_conformance"
FILES = sorted(SUITE.glob("*/*.mcap")) if SUITE.is_dir() else []


def _expected(path: Path) -> dict[str, list]:
    doc = json.loads(path.with_suffix(".json").read_text())
    out: dict[str, list] = {}
    data_section = True
    for r in doc["records"]:
        f = dict(r["fields"])
        if r["type"] == "DataEnd":
            data_section = False
        out.setdefault(r["type"] + ("" if data_section else "@summary"), []).append(f)
    return out


def _found(path: Path):
    scan = scan_mcap(path)
    msgs = []
    for blk in scan.blocks():
        for i in range(len(blk)):
            msgs.append(
                (
                    int(blk.channel_id[i]),
                    int(blk.sequence[i]),
                    int(blk.log_time[i]),
                    int(blk.publish_time[i]),
                    bytes(blk.payload(i)),
                )
            )
    scan.close()
    return scan, msgs


def test_suite_present():
    if not SUITE.is_dir():
        pytest.skip(f"conformance data {SUITE} is absent")
    assert len(FILES) >= 200  # 208 variants upstream


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_conformance_file(path: Path):
    exp = _expected(path)
    scan, msgs = _found(path)
    assert scan.problems == [] and not scan.truncated
    want_msgs = [
        (
            int(m["channel_id"]),
            int(m["sequence"]),
            int(m["log_time"]),
            int(m["publish_time"]),
            bytes(int(x) for x in m["data"]),
        )
        for m in exp.get("Message", [])
    ]
    assert msgs == want_msgs
    want_schemas = {
        int(s["id"]): (s["name"], s["encoding"], bytes(int(x) for x in s["data"]))
        for s in exp.get("Schema", []) + exp.get("Schema@summary", [])
    }
    assert {k: (v.name, v.encoding, v.data) for k, v in scan.schemas.items()} == want_schemas
    want_channels = {
        int(c["id"]): (int(c["schema_id"]), c["topic"], c["message_encoding"], c["metadata"])
        for c in exp.get("Channel", []) + exp.get("Channel@summary", [])
    }
    got_channels = {
        k: (v.schema_id, v.topic, v.message_encoding, v.metadata) for k, v in scan.channels.items()
    }
    assert got_channels == want_channels
    want_att = [
        (
            a["name"],
            a["media_type"],
            int(a["log_time"]),
            int(a["create_time"]),
            bytes(int(x) for x in a["data"]),
        )
        for a in exp.get("Attachment", [])
    ]
    assert [
        (a.name, a.media_type, a.log_time, a.create_time, a.data) for a in scan.attachments
    ] == want_att
    assert scan.metadata == [(m["name"], m["metadata"]) for m in exp.get("Metadata", [])]
    stats = exp.get("Statistics@summary")
    if stats:
        s = stats[0]
        assert scan.statistics is not None
        assert scan.statistics["message_count"] == int(s["message_count"])
        assert scan.statistics["channel_count"] == int(s["channel_count"])
        assert scan.statistics["attachment_count"] == int(s["attachment_count"])
        assert scan.statistics["metadata_count"] == int(s["metadata_count"])
        assert scan.statistics["channel_message_counts"] == {
            int(k): int(v) for k, v in s["channel_message_counts"].items()
        }
        assert scan.statistics["message_count"] == len(msgs)
    # The high-level reader accepts the file and says precisely why there are no frames.
    res = read_mcap(path)
    assert res.kind == "no-frames" and len(res.frames) == 0
    assert "no CAN frame channels" in res.problems[-1]
    for c in want_channels.values():
        assert c[1] in res.problems[-1]


def test_truncated_conformance_file_reports_not_raises(tmp_path):
    if not SUITE.is_dir():
        pytest.skip(f"conformance data {SUITE} is absent")
    src = SUITE / "TenMessages" / "TenMessages-ch-mx-st-sum.mcap"
    data = src.read_bytes()
    for cut in np.linspace(9, len(data) - 1, 25).astype(int):
        p = tmp_path / "t.mcap"
        p.write_bytes(data[:cut])
        scan, msgs = _found(p)
        assert scan.truncated and scan.problems
        assert len(msgs) in (0, 10)  # the single chunk is either complete or lost
