"""CAN log files: python-can's samples load exactly, bad inputs fail cleanly, writers round-trip."""

from __future__ import annotations

import collections
import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.errors import InputFormatError, NoMatchingFramesError, ProfileError
from jerboa_lab.ingest import load, read_frames
from jerboa_lab.ingest.accounting import account
from jerboa_lab.ingest.canlog import read_log, write_log
from jerboa_lab.model.frames import FrameBatch, FrameFlags

SAMPLES = [
    "issue_1256.asc",
    "issue_1299.asc",
    "logfile.asc",
    "logfile_errorframes.asc",
    "test_CanMessage.asc.gz",
    "issue_1905.blf",
    "test_CanMessage.blf",
    "test_CanFdMessage64.blf",
    "test_CanErrorFrameExt.blf",
    "test_CanMessage.trc",
    "test_CanMessage_V2_1.trc",
]


@pytest.fixture(scope="module")
def samples(testdata: Path) -> Path:
    d = testdata / "can_samples" / "python-can"
    if not d.is_dir():
        pytest.skip(f"python-can samples folder {d} is absent")
    return d


def reference(path: Path) -> list:
    import can

    with can.LogReader(str(path)) as r:
        return list(r)


@pytest.mark.parametrize("name", SAMPLES)
def test_python_can_samples_match_python_cans_reader(samples, profile, name):
    path = samples / name
    ref = reference(path)
    frames, info = read_log(path)
    assert len(frames) == len(ref) > 0
    assert frames.arb_id.tolist() == [m.arbitration_id for m in ref]
    assert (frames.flags & FrameFlags.ERROR != 0).tolist() == [m.is_error_frame for m in ref]
    assert (frames.flags & FrameFlags.EXTENDED != 0).tolist() == [m.is_extended_id for m in ref]
    for i, m in enumerate(ref):
        n = min(len(m.data or b""), 8)
        assert bytes(frames.data[i, :n]) == bytes(m.data[:n])
    # timestamps: ours are absolute where the file says when it started (ASC header date)
    d_ours, d_ref = np.diff(frames.t), np.diff([m.timestamp for m in ref])
    np.testing.assert_allclose(d_ours, d_ref, atol=2e-6)
    assert len(info.channel_index) == len(ref)
    assert [info.channels[c] for c in info.channel_index] == [str(m.channel) for m in ref]


@pytest.mark.parametrize("name", SAMPLES)
def test_python_can_samples_account_as_foreign_traffic(samples, profile, name):
    """Not Jerboa frames: IDs outside the DBC are unknown, DBC IDs with other lengths malformed."""
    ref = reference(samples / name)
    frames, _ = read_log(samples / name)
    st = account(frames, profile)
    known = {m.frame_id: m.length for m in profile.db.messages}
    data = [m for m in ref if not m.is_error_frame and not m.is_remote_frame]
    want_unknown = collections.Counter(
        m.arbitration_id for m in data if m.is_extended_id or m.arbitration_id not in known
    )
    assert st.unknown_ids == dict(want_unknown)
    assert st.error_frames == sum(m.is_error_frame for m in ref)
    assert st.frames == len(ref)
    per_id = collections.Counter(
        (m.arbitration_id, m.is_extended_id) for m in ref if not m.is_error_frame
    )
    assert {(s.arb_id, s.extended): s.frames for s in st.per_id.values()} == dict(per_id)


def test_issue_1256_has_dbc_ids_with_the_wrong_length(samples, profile):
    # 0x011 and 0x012 are Arm (2 bytes) and LabHeartbeat (1 byte) in our DBC; the log's are longer
    frames, _ = read_log(samples / "issue_1256.asc")
    st = account(frames, profile)
    ref = reference(samples / "issue_1256.asc")
    for arb in (0x011, 0x012):
        assert st.wrong_dlc[arb] == sum(
            m.arbitration_id == arb and m.dlc != profile.codec.by_id[arb].length for m in ref
        )
    assert st.decodable_frames == 0
    # loading such a log is refused, naming the wrong lengths; asked not to check, the table
    # has no decoded rows, with the foreign traffic counted
    with pytest.raises(NoMatchingFramesError, match=r"0x011 \d+ \(wrong length for Arm"):
        load(samples / "issue_1256.asc", profile=profile)
    tel = load(samples / "issue_1256.asc", profile=profile, require=False)
    assert len(tel) == 0
    assert sum(tel.meta.unknown_ids.values()) == sum(st.unknown_ids.values())


def test_candump_conversion_equals_its_asc_source(testdata):
    asc = testdata / "can_samples" / "python-can" / "issue_1256.asc"
    log = testdata / "can_samples" / "derived" / "issue_1256_from_asc.log"
    if not log.exists():
        pytest.skip(f"{log} is absent")
    a, _ = read_log(asc)
    b, info = read_log(log)
    assert info.format == "candump" and info.channels == ["can0"]
    assert np.array_equal(a.arb_id, b.arb_id) and np.array_equal(a.data, b.data)
    np.testing.assert_allclose(np.diff(a.t), np.diff(b.t), atol=2e-6)


def test_screen_format_candump_is_refused_with_the_line(testdata):
    path = testdata / "can_samples" / "open3e-fork" / "candump_screenformat.log"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    with pytest.raises(InputFormatError) as e:
        read_log(path)
    msg = str(e.value)
    assert "line 1" in msg and "screen format" in msg and "candump -L" in msg
    assert "\n" not in msg


def test_garbage_line_is_reported_by_number(tmp_path):
    p = tmp_path / "bad.log"
    p.write_text(
        "(1.000000) can0 100#0102\n(1.001000) can0 101#03\n\n(1.002000) can0 10G#zz\n(1.003) can0 1#00\n"
    )
    with pytest.raises(
        InputFormatError, match=r"bad\.log: line 4: cannot parse '\(1\.002000\) can0 10G#zz'"
    ):
        read_log(p, strict=True)
    # by default the bad lines are skipped and named, the good frames kept
    frames, info = read_log(p)
    assert frames.arb_id.tolist() == [0x100, 0x101]
    assert [d.lineno for d in info.damaged] == [4, 5]


def test_screen_line_inside_a_timestamped_log(tmp_path):
    p = tmp_path / "mixed.log"
    p.write_text("(1.0) can0 100#01\n  can0  123   [2]  01 02\n")
    with pytest.raises(InputFormatError, match="line 2: this is candump's default screen format"):
        read_log(p, strict=True)
    frames, info = read_log(p)
    assert len(frames) == 1 and info.damaged[0].reason == "candump screen format, no timestamp"


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc", ".log.gz"])
def test_binary_junk_and_empty_files_fail_cleanly(tmp_path, suffix):
    junk = tmp_path / f"junk{suffix}"
    junk.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)))
    with pytest.raises(InputFormatError, match="junk"):
        read_log(junk)
    empty = tmp_path / f"empty{suffix}"
    if suffix.endswith(".gz"):
        with gzip.open(empty, "wb"):
            pass
    else:
        empty.write_bytes(b"")
    with pytest.raises(InputFormatError, match="empty"):
        read_log(empty)


def test_unknown_suffix(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"\0" * 10)
    with pytest.raises(InputFormatError, match="unknown file type"):
        read_frames(p)
    with pytest.raises(InputFormatError, match="gzip'd BLF"):
        read_log(tmp_path / "x.blf.gz")


def jerboa_frames(profile, n: int = 300) -> FrameBatch:
    t = 1.7e9 + np.arange(n) * 0.002
    rng = np.random.default_rng(5)
    parts = []
    for name in ("Boom", "MotorStatusHipLeft", "GainAck", "EStop"):
        lay = profile.codec.messages[name]
        data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
        data[:, lay.length :] = 0
        parts.append(profile.codec.batch(name, t + 1e-4 * len(parts), data))
    ext = FrameBatch.from_arrays(
        t[:5] + 5e-5, 0x18FF1234, np.ones((5, 8)), flags=FrameFlags.EXTENDED
    )
    return FrameBatch.concat([*parts, ext]).sorted_by_time()


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".log.gz", ".asc.gz"])
def test_writers_round_trip(tmp_path, profile, suffix):
    fb = jerboa_frames(profile)
    out = tmp_path / f"rt{suffix}"
    assert write_log(out, fb) == len(fb)
    back, _ = read_log(out)
    assert len(back) == len(fb)
    assert np.array_equal(back.arb_id, fb.arb_id)
    assert np.array_equal(back.dlc, fb.dlc)
    assert np.array_equal(back.data, fb.data)
    assert np.array_equal(back.flags & FrameFlags.EXTENDED, fb.flags & FrameFlags.EXTENDED)
    # candump and BLF keep absolute time; ASC keeps microseconds relative to its header date
    np.testing.assert_allclose(back.t - back.t[0], fb.t - fb.t[0], atol=2e-6)
    if suffix in (".log", ".blf", ".log.gz"):
        np.testing.assert_allclose(back.t, fb.t, atol=2e-6, rtol=0)


def test_profile_with_a_malformed_dbc_is_refused(testdata, tmp_path):
    """A profile TOML pointing at each of cantools' test DBCs: refused with file and reason."""
    from jerboa_lab.model.profile import DATA_DIR, load_profile

    d = testdata / "can_samples" / "cantools"
    dbcs = sorted(d.glob("*.dbc"))
    if not dbcs:
        pytest.skip(f"no cantools DBCs in {d}")
    base = (DATA_DIR / "jerboa-boom-v1.toml").read_text()
    for dbc in dbcs:
        local = tmp_path / dbc.name
        shutil.copyfile(dbc, local)
        toml = tmp_path / f"{dbc.stem}.toml"
        toml.write_text(base.replace('dbc = "jerboa-boom-v1.dbc"', f'dbc = "{dbc.name}"'))
        with pytest.raises(ProfileError) as e:
            load_profile(toml)
        assert dbc.name in str(e.value)
        if dbc.name == "bad_message_length.dbc":
            assert "invalid DBC" in str(e.value)
        else:  # valid DBCs of other machines lack the Jerboa's messages
            assert "missing" in str(e.value) or "not supported" in str(e.value)
