"""No silent empty result (issue 14, item 6): a log the profile does not describe fails loudly.

A real candump log of another bus (python-can's issue_1256 sample: six IDs, three of which
collide with the Jerboa's lab-side IDs but with other lengths) and a simulated Jerboa log with
its Boom message removed. Every command names what the log held (its most frequent IDs with
their counts, counted here independently) and what the profile expected.
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

import jerboa_lab
from jerboa_lab.analysis.batch import no_strides_reason
from jerboa_lab.cli import main
from jerboa_lab.errors import MissingQuantityError, NoMatchingFramesError
from jerboa_lab.ingest.canlog import read_log, write_log
from jerboa_lab.model.frames import FrameBatch


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def foreign(testdata):
    return testdata / "can_samples" / "derived" / "issue_1256_from_asc.log"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """A 3 s point-mass run as candump, the same without its Boom frames, and a still robot."""
    d = tmp_path_factory.mktemp("coverage")
    log = d / "run.log"
    assert main(["sim", "--body", "point-mass", "--duration", "3", "-o", str(log)]) == 0
    frames, _ = read_log(log)
    from jerboa_lab.model.profile import load_profile

    boom = load_profile().frame_id("Boom")
    write_log(d / "noboom.log", frames.take(frames.arb_id != boom))
    still = d / "still.log"
    assert main(["sim", "--still", "--duration", "3", "-o", str(still)]) == 0
    return {"log": log, "noboom": d / "noboom.log", "still": still, "boom_id": boom}


def _top_ids(path, k: int = 10) -> list[tuple[int, int]]:
    """The ``k`` most frequent IDs of a log, counted from python-can's own reader."""
    import can

    c = Counter(m.arbitration_id for m in can.LogReader(str(path)))
    return sorted(c.items(), key=lambda kv: (-kv[1], kv[0]))[:k]


def test_load_of_a_foreign_log_raises_naming_its_ids(foreign) -> None:
    with pytest.raises(NoMatchingFramesError) as ei:
        jerboa_lab.load(foreign)
    top = _top_ids(foreign)
    assert list(ei.value.seen) == top
    msg = str(ei.value)
    for arb, n in top:
        assert f"0x{arb:03X} {n}" in msg
    assert "wrong length for Arm" in msg  # 0x011 is the profile's Arm, with 8 bytes not 2
    assert ("Boom", 0x100) in ei.value.expected and "Boom 0x100" in msg
    assert "EStop" not in dict(ei.value.expected)  # the lab's own messages are not expected


@pytest.mark.parametrize(
    "argv",
    [
        ("strides", "{log}", "-o", "{tmp}/s.csv", "--jobs", "1"),
        ("convert", "{log}", "-o", "{tmp}/t.parquet"),
        ("export", "{log}", "--rrd", "{tmp}/x.rrd"),
        ("report", "{log}", "-o", "{tmp}/r.html", "--jobs", "1"),
    ],
)
def test_commands_exit_1_naming_what_was_seen(foreign, tmp_path, capsys, argv) -> None:
    args = [a.format(log=foreign, tmp=tmp_path) for a in argv]
    code, _, err = run_cli(capsys, *args, "--no-progress")
    assert code == 1, err
    assert "0x064 795" in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_info_lists_the_unknown_ids_top_ten_and_more(tmp_path, capsys) -> None:
    n_ids = 14
    rng = np.random.default_rng(0)
    counts = rng.permutation(np.arange(20, 20 + 3 * n_ids, 3))
    ids = 0x600 + np.arange(n_ids)
    arb = np.repeat(ids, counts)
    rng.shuffle(arb)
    t = 1.7e9 + 1e-3 * np.arange(arb.size)
    data = np.zeros((arb.size, 8), np.uint8)
    path = tmp_path / "other.log"
    write_log(path, FrameBatch.from_arrays(t, arb.astype(np.uint32), data, 8))
    code, out, _ = run_cli(capsys, "info", path, "--json", "--no-progress")
    assert code == 0
    d = json.loads(out)
    want = sorted(zip(ids.tolist(), counts.tolist(), strict=True), key=lambda kv: -kv[1])
    assert [(int(u["id"], 16), u["frames"]) for u in d["unknown_ids_top"]] == want[:10]
    assert d["unknown_ids_more"] == n_ids - 10 and d["matches_profile"] is False
    code, text, _ = run_cli(capsys, "info", path, "--no-progress")
    line = next(ln for ln in text.splitlines() if ln.startswith("unknown IDs "))
    assert line.endswith(f"and {n_ids - 10} more")
    assert f"0x{want[0][0]:03X} {want[0][1]}" in line and "no frame matches the profile" in text


def test_a_missing_boom_message_is_a_missing_quantity(runs, tmp_path, capsys) -> None:
    with pytest.raises(MissingQuantityError) as ei:
        jerboa_lab.load(runs["noboom"], require=True)
    assert ei.value.missing == ("x_m", "z_m", "phi1_rad")
    assert ("Boom", runs["boom_id"]) in ei.value.expected
    # the library default reads it and notes what is missing
    tel = jerboa_lab.load(runs["noboom"])
    assert tel.meta.extra["missing_quantities"]["columns"] == ["x_m", "z_m", "phi1_rad"]
    assert np.isfinite(tel["theta1_rad"]).any() and not np.isfinite(tel["z_m"]).any()
    code, _, err = run_cli(capsys, "strides", runs["noboom"], "-o", tmp_path / "s.csv",
                           "--no-progress", "--jobs", "1")  # fmt: skip
    assert code == 1 and "z_m (boom elevation)" in err and "Boom 0x100" in err
    # convert writes the table (motor data is still data) and exits 2, naming the quantity
    code, _, err = run_cli(capsys, "convert", runs["noboom"], "-o", tmp_path / "t.csv",
                           "--no-progress")  # fmt: skip
    assert code == 2 and "z_m" in err and (tmp_path / "t.csv").exists()
    # one good and one incomplete file: partial, the incomplete one named as failed
    code, _, err = run_cli(capsys, "strides", runs["log"], runs["noboom"], "-o",
                           tmp_path / "both.csv", "--no-progress", "--jobs", "1",
                           "--no-verdicts")  # fmt: skip
    assert code == 2 and err.count("noboom.log: skipped:") == 1


def test_zero_strides_is_a_warning_that_says_why(runs, tmp_path, capsys) -> None:
    code, stdout, err = run_cli(capsys, "strides", runs["still"], "-o", tmp_path / "s.csv",
                                "--no-progress", "--jobs", "1")  # fmt: skip
    assert code == 1  # no input gave a stride
    assert "still.log: warning: 0 strides" in err and "not hopping" in err
    tel = jerboa_lab.load(runs["log"])
    assert no_strides_reason(tel, 0).startswith("no touchdown found")  # it hops: not "not hopping"
