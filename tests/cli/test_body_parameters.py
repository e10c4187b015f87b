"""Body parameters for logs without metadata (issue 14, item 8): ``--set`` and ``LOG.jerboa.toml``.

A planar run with its CoM 2 mm forward and 8 mm up and a 120 g tail is simulated to MCAP (whose
session metadata declares both) and converted to candump, which carries none of it. Analysed
as is, the .log's kappa is off the MCAP's by about 0.03 (the issue's 0.032 against 0.012); with
the parameters given by --set or by the sidecar file it is the MCAP's, stride by stride, up to
the microsecond rounding of candump timestamps.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tests.cli.conftest import run_cli, sim

COM = (0.002, 0.008)
TAIL_KG = 0.12
SETS = (
    "--set",
    f"robot.com_offset_m=[{COM[0]},{COM[1]}]",
    "--set",
    f"session.tail_mass_kg={TAIL_KG}",
)


@pytest.fixture(scope="module")
def planar(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("body")
    mcap = sim(d / "run.mcap", "planar", 0, 5.0, "--com-offset", f"{COM[0]},{COM[1]}",
               "--tail-mass", str(TAIL_KG))  # fmt: skip
    from jerboa_lab.cli import main

    assert main(["convert", str(mcap), "-o", str(d / "run.log"), "--no-progress"]) == 0
    return {"dir": d, "mcap": mcap, "log": d / "run.log"}


def _strides(capsys, log, out, *extra) -> tuple[pd.DataFrame, str]:
    code, stdout, err = run_cli(capsys, "strides", log, "-o", out, "--no-progress", "--jobs", "1",
                                "--no-verdicts", "-f", *extra)  # fmt: skip
    assert code == 0, err
    return pd.read_parquet(out), stdout


def test_set_gives_the_log_the_mcaps_kappa(planar, tmp_path, capsys) -> None:
    ref, _ = _strides(capsys, planar["mcap"], tmp_path / "m.parquet")
    plain, _ = _strides(capsys, planar["log"], tmp_path / "l.parquet")
    given, stdout = _strides(capsys, planar["log"], tmp_path / "s.parquet", *SETS)
    assert len(ref) >= 5 and len(ref) == len(plain) == len(given)
    np.testing.assert_allclose(given["t_td"], ref["t_td"], atol=1e-4)  # the same strides
    d_plain = np.nanmedian(np.abs(plain["kappa"] - ref["kappa"]))
    d_given = np.nanmedian(np.abs(given["kappa"] - ref["kappa"]))
    assert d_plain > 0.01  # the CoM offset matters: without it kappa is off
    assert d_given < 1e-3 and d_given < d_plain / 50
    # the attitude a = M2 (phi1, phi2) needs the session's tail mass (i_b unchanged)
    for col in ("a1_td", "a2_td"):
        assert np.nanmedian(np.abs(plain[col] - ref[col])) > 1e-4
        assert np.nanmax(np.abs(given[col] - ref[col])) < 1e-6
    # what was used is printed and in the Parquet metadata
    assert "robot.com_offset_m = [0.002, 0.008] (--set)" in stdout
    inputs = json.loads(pq.read_schema(tmp_path / "s.parquet").metadata[b"jerboa_lab.inputs"])
    bp = inputs[0]["body_parameters"]
    assert bp["set"] == {"robot.com_offset_m": list(COM), "session.tail_mass_kg": TAIL_KG}
    assert set(bp["from"].values()) == {"--set"}


def test_sidecar_file_beside_the_log(planar, tmp_path, capsys) -> None:
    import shutil

    log = tmp_path / "side.log"
    shutil.copy(planar["log"], log)
    side = tmp_path / "side.log.jerboa.toml"
    side.write_text(
        f"[robot]\ncom_offset_m = [{COM[0]}, {COM[1]}]\n[session]\ntail_mass_kg = {TAIL_KG}\n"
    )
    ref, _ = _strides(capsys, planar["mcap"], tmp_path / "m.parquet")
    got, stdout = _strides(capsys, log, tmp_path / "side.parquet")
    assert np.nanmedian(np.abs(got["kappa"] - ref["kappa"])) < 1e-3
    assert np.nanmax(np.abs(got["a1_td"] - ref["a1_td"])) < 1e-6
    assert "(side.log.jerboa.toml)" in stdout
    inputs = json.loads(pq.read_schema(tmp_path / "side.parquet").metadata[b"jerboa_lab.inputs"])
    assert inputs[0]["body_parameters"]["from"]["robot.com_offset_m"] == str(side)
    # --set wins over the sidecar; --no-sidecar ignores it
    over, _ = _strides(capsys, log, tmp_path / "o.parquet", "--set", "robot.com_offset_m=[0,0]",
                       "--set", "session.tail_mass_kg=0.15")  # fmt: skip
    plain, _ = _strides(capsys, planar["log"], tmp_path / "l.parquet")
    ignored, _ = _strides(capsys, log, tmp_path / "n.parquet", "--no-sidecar")
    for t in (over, ignored):
        np.testing.assert_allclose(t["kappa"], plain["kappa"], atol=1e-9)


def test_convert_keeps_the_body_parameters_in_the_table(planar, tmp_path, capsys) -> None:
    out = tmp_path / "t.parquet"
    code, _, err = run_cli(capsys, "convert", planar["log"], "-o", out, "--no-progress", *SETS)
    assert code == 0, err
    meta = json.loads(pq.read_schema(out).metadata[b"jerboa_lab.meta"])
    assert meta["extra"]["body_parameters"]["set"]["session.tail_mass_kg"] == TAIL_KG
    assert meta["extra"]["profile_overrides"] == {"robot.com_offset_m": list(COM)}


def test_a_forward_com_offset_alone(planar, tmp_path, capsys) -> None:
    """``--set robot.com_offset_m=X`` (the issue's spelling) is ``[X, 0]``, as ``sim --com-offset X``."""
    one, _ = _strides(
        capsys, planar["log"], tmp_path / "a.parquet", "--set", "robot.com_offset_m=0.002"
    )
    two, _ = _strides(
        capsys, planar["log"], tmp_path / "b.parquet", "--set", "robot.com_offset_m=[0.002,0]"
    )
    np.testing.assert_array_equal(one["kappa"], two["kappa"])
    plain, _ = _strides(capsys, planar["log"], tmp_path / "l.parquet")
    assert np.nanmax(np.abs(one["kappa"] - plain["kappa"])) > 1e-4  # it was applied


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ("robot.com_offset_m=[1,2,3]", "robot.com_offset_m"),  # a profile error names the key
        ("session.tail_mass_kg=-1", "session.tail_mass_kg"),
        ("session.colour=red", "unknown session key"),
        ("com_offset_m", "KEY=VALUE"),
    ],
)
def test_bad_settings_are_one_line_errors(planar, tmp_path, capsys, item, needle) -> None:
    code, _, err = run_cli(capsys, "export", planar["log"], "--rrd", tmp_path / "x.rrd",
                           "--no-progress", "--set", item)  # fmt: skip
    assert code == 1 and needle in err and "Traceback" not in err
    assert not (tmp_path / "x.rrd").exists()


def test_set_wins_over_the_recordings_metadata(planar, tmp_path, capsys) -> None:
    """On the MCAP, --set replaces what its session declares (and says what it replaced)."""
    import jerboa_lab

    plain, _ = _strides(capsys, planar["log"], tmp_path / "l.parquet")
    forced, _ = _strides(capsys, planar["mcap"], tmp_path / "m.parquet", "--set",
                         "robot.com_offset_m=[0,0]", "--set", "session.tail_mass_kg=0.15")  # fmt: skip
    assert np.nanmedian(np.abs(forced["kappa"] - plain["kappa"])) < 1e-3
    tel = jerboa_lab.load(planar["mcap"], settings={"robot.com_offset_m": [0, 0]})
    replaced = tel.meta.extra["body_parameters"]["replaced_metadata"]
    assert json.loads(replaced["jerboa.session.com_offset_m"]) == list(COM)
