"""Fault injection into mapping files (decoded-signal MCAPs -> telemetry columns).

Every malformed mapping TOML gets a one-line ConfigError naming the file, the entry and key, and
the problem. The CLI path (``jerboa-lab convert ... --mapping BAD``) prints one line and exits 1.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.ingest.mapping import load_mapping

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_MCAP = ROOT / "examples" / "decoded-signals.mcap"

BASE = """\
[defaults]
time = "log_time"

[[signal]]
topic = "/robot/boom"
field = "height_mm"
column = "z_m"
scale = 0.001

[[signal]]
topic = "/robot/joints"
field = "joints[0].angle_rad"
column = "theta1_rad"
"""


def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


_SECOND = (
    '[[signal]]\ntopic = "/robot/joints"\nfield = "joints[0].angle_rad"\ncolumn = "theta1_rad"\n'
)

# (id, file contents, key the message must name or None, words it must contain)
CASES = [
    ("missing-topic", edit('topic = "/robot/boom"\n', ""), "signal[1].topic", ("missing",)),
    ("topic-not-text", edit('topic = "/robot/boom"', "topic = 5"), "signal[1].topic", ()),
    ("empty-field", edit('field = "height_mm"', 'field = ""'), "signal[1].field", ("missing",)),
    ("bad-field-path", edit('field = "height_mm"', 'field = "joints[x]"'), "signal[1].field",
     ("bad field path", "character 7")),
    ("unknown-column", edit('column = "z_m"', 'column = "z_mm"'), "signal[1].column",
     ("'z_mm' is not a mappable telemetry column", "docs/telemetry.md")),
    ("time-column", edit('column = "z_m"', 'column = "t_s"'), "signal[1].column", ("'t_s'",)),
    ("validity-column", edit('column = "z_m"', 'column = "valid_boom"'), "signal[1].column",
     ("not a mappable",)),
    ("duplicate-column", edit('column = "theta1_rad"', 'column = "z_m"'), "signal[2].column",
     ("already fed by signal[1]",)),
    ("nan-scale", edit("scale = 0.001", "scale = nan"), "signal[1].scale", ("finite", "nan")),
    ("inf-scale", edit("scale = 0.001", "scale = -inf"), "signal[1].scale", ("finite", "inf")),
    ("text-scale", edit("scale = 0.001", 'scale = "0.001"'), "signal[1].scale", ("finite",)),
    ("bool-offset", edit("scale = 0.001", "scale = 0.001\noffset = true"), "signal[1].offset",
     ("finite",)),
    ("time-not-text", edit('time = "log_time"', "time = 5"), "defaults.time",
     ("'log_time', 'publish_time' or a field path",)),
    ("time-bad-path", edit('time = "log_time"', 'time = "a..b"'), "defaults.time",
     ("bad field path",)),
    ("typo-key", edit('column = "z_m"', 'colum = "z_m"'), "signal[1]",
     ("unknown key(s) ['colum']", "allowed")),
    ("typo-table", edit("[defaults]", "[default]"), None, ("unknown table(s) ['default']",)),
    ("defaults-not-table", 'defaults = 3\n' + BASE.replace('[defaults]\ntime = "log_time"\n', ""),
     None, ("[defaults] must be a table",)),
    ("signal-not-array", BASE.replace("[[signal]]", "[signal]", 1).replace(_SECOND, ""), None,
     ("no [[signal]] entries",)),
    ("empty-file", "", None, ("no [[signal]] entries",)),
    ("toml-syntax", BASE + "[[signal\n", None, ("invalid TOML", "line 14")),
    ("not-utf8", edit("/robot/boom", "/robot/bøom").encode("latin-1"), None, ("utf-8",)),
    ("binary", bytes((i * 151 + 7) % 256 for i in range(2000)), None, ("utf-8",)),
]  # fmt: skip


def _write(tmp_path: Path, text: str | bytes) -> Path:
    p = tmp_path / "map.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return p


def _check(msg: str, path: Path, key: str | None, words: tuple[str, ...]) -> None:
    assert "\n" not in msg and msg.isprintable(), msg
    assert msg.startswith(f"{path}: "), msg
    if key is not None:
        assert f": {key}" in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_base_mapping_loads(tmp_path):
    m = load_mapping(_write(tmp_path, BASE))
    assert [s.column for s in m.signals] == ["z_m", "theta1_rad"]
    assert m.signals[0].scale == 0.001 and m.signals[1].field == ("joints", 0, "angle_rad")


@pytest.mark.parametrize("cid,text,key,words", CASES, ids=[c[0] for c in CASES])
def test_malformed_mapping_gives_a_one_line_error(tmp_path, cid, text, key, words):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_mapping(p)
    _check(str(ei.value), p, key, words)


@pytest.mark.parametrize("what", ["folder", "missing"])
def test_mapping_path_that_is_not_a_file(tmp_path, what):
    p = tmp_path if what == "folder" else tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as ei:
        load_mapping(p)
    words = ("Is a directory",) if what == "folder" else ("No such file",)
    _check(str(ei.value), p, None, ("cannot read mapping file", *words))


@pytest.mark.parametrize("scale", ["0.0", "-1e-9"])
def test_nonpositive_time_scale_is_refused(tmp_path, scale):
    p = _write(tmp_path, edit('time = "log_time"', f'time = "t"\ntime_scale = {scale}'))
    with pytest.raises(ConfigError) as ei:
        load_mapping(p)
    _check(str(ei.value), p, "defaults.time_scale", ())


@pytest.mark.skipif(not EXAMPLE_MCAP.exists(), reason="examples/decoded-signals.mcap not built")
@pytest.mark.parametrize("cid", ["unknown-column", "typo-key", "not-utf8"])
def test_cli_convert_with_a_bad_mapping_prints_one_line(tmp_path, cid):
    text, key, words = next((c[1], c[2], c[3]) for c in CASES if c[0] == cid)
    p = _write(tmp_path, text)
    out = tmp_path / "out.csv"
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "convert", str(EXAMPLE_MCAP), "--mapping", str(p),
         "-o", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("jerboa-lab: error: ")
    _check(lines[0].removeprefix("jerboa-lab: error: "), p, key, words)
    assert not out.exists()
