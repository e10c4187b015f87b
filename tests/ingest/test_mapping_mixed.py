"""The mapping path (issue 14, item 7): ``valid`` needs every quantity, ``--mapping`` on every
command that reads logs, and CAN frames mixed with mapped topics in one MCAP.

The mixed file is made from a simulated run: every CAN frame but the Boom's as ROS 2
``can_msgs/msg/Frame`` messages, and the boom quantities (x, z, pitch) the Boom frames carried
as a JSON topic, from the run's own telemetry. Read with a mapping it must give the run's
telemetry and strides back.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import jerboa_lab
from jerboa_lab.analysis.strides import analyze
from jerboa_lab.cli import main
from jerboa_lab.errors import MissingQuantityError
from jerboa_lab.ingest import read_frames
from jerboa_lab.ingest.mcap import read_mcap
from jerboa_lab.ingest.mcap.decoders.cdr import ROS2_FRAME_MSGDEF, encode_ros2_frame
from tests.ingest.test_mcap_thirdparty import write_mcap

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "decoded-signals.mcap"
JOINTS_ONLY = {
    "defaults": {"time": "stamp"},
    "signal": [
        {"topic": "/robot/joints", "field": "joints[0].angle_rad", "column": "theta1_rad"},
        {"topic": "/robot/joints", "field": "joints[1].angle_rad", "column": "phi2_rad"},
    ],
}
BOOM_MAP = """\
[defaults]
time = "t"
[[signal]]
topic = "/lab/boom"
field = "x"
column = "x_m"
[[signal]]
topic = "/lab/boom"
field = "z"
column = "z_m"
[[signal]]
topic = "/lab/boom"
field = "pitch"
column = "phi1_rad"
"""


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_valid_needs_every_quantity_not_only_the_mapped_ones(tmp_path, capsys) -> None:
    res = read_mcap(EXAMPLE, mapping=JOINTS_ONLY)
    tel = res.telemetry
    assert np.isfinite(tel["theta1_rad"]).all()  # the joints were read...
    assert not tel["valid"].any() and not tel["valid_boom"].any()  # ...but no boom: never valid
    full = read_mcap(EXAMPLE, mapping=ROOT / "examples" / "mapping-decoded.toml").telemetry
    assert full["valid"].all()  # every quantity mapped: valid as before
    m = tmp_path / "joints.toml"
    m.write_text(
        '[defaults]\ntime = "stamp"\n'
        + "".join(
            f'[[signal]]\ntopic = "{s["topic"]}"\nfield = "{s["field"]}"\ncolumn = "{s["column"]}"\n'
            for s in JOINTS_ONLY["signal"]
        )
    )
    with pytest.raises(MissingQuantityError) as ei:
        jerboa_lab.load(EXAMPLE, mapping=m, require=True)
    assert ei.value.missing == ("x_m", "z_m", "phi1_rad")
    assert str(m) in str(ei.value)
    for argv in (("strides", EXAMPLE, "-o", tmp_path / "s.csv", "--jobs", "1"),
                 ("export", EXAMPLE, "--rrd", tmp_path / "x.rrd")):  # fmt: skip
        code, _, err = run_cli(capsys, *argv, "--mapping", m, "--no-progress")
        assert code == 1 and "z_m (boom elevation)" in err, err


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("mixed")
    run = d / "run.mcap"
    assert main(["sim", "--body", "point-mass", "--duration", "3", "-o", str(run)]) == 0
    tel = jerboa_lab.load(run)
    frames, _ = read_frames(run)
    from jerboa_lab.model.profile import load_profile

    keep = frames.arb_id != load_profile().frame_id("Boom")
    can = []
    for t, arb, dlc, data in zip(frames.t[keep], frames.arb_id[keep], frames.dlc[keep],
                                 frames.data[keep], strict=True):  # fmt: skip
        can.append((int(round(t * 1e9)), encode_ros2_frame(float(t), int(arb), bytes(data[:dlc]))))
    boom = []
    ok = np.flatnonzero(tel["valid_boom"])
    for k in ok:
        t = tel.meta.t0_unix + float(tel["t_s"][k])
        doc = {"t": t, "x": float(tel["x_m"][k]), "z": float(tel["z_m"][k]),
               "pitch": float(tel["phi1_rad"][k])}  # fmt: skip
        boom.append((int(round(t * 1e9)), json.dumps(doc).encode()))
    path = d / "mixed.mcap"
    schema = ("lab.Boom", "jsonschema", b'{"type": "object"}')
    write_mcap(path, [
        ("/can/rx", "cdr", ("can_msgs/msg/Frame", "ros2msg", ROS2_FRAME_MSGDEF.encode()), can),
        ("/lab/boom", "json", schema, boom),
    ])  # fmt: skip
    mapping = d / "boom.toml"
    mapping.write_text(BOOM_MAP)
    return {"run": run, "tel": tel, "mixed": path, "mapping": mapping, "dir": d}


def test_can_frames_and_mapped_topics_give_one_table(mixed) -> None:
    ref = mixed["tel"]
    tel = jerboa_lab.load(mixed["mixed"], mapping=mixed["mapping"], require=True)
    assert tel.meta.extra["mixed_with_frames"] and tel.meta.extra["mapped_columns"] == [
        "phi1_rad", "x_m", "z_m"
    ]  # fmt: skip
    assert abs(tel.meta.t0_unix - ref.meta.t0_unix) < 2e-3  # the first frame is not a Boom's
    t, tr = tel.meta.t0_unix + tel["t_s"], ref.meta.t0_unix + ref["t_s"]
    at = np.interp(t, tr, ref["valid"].astype(float)) == 1.0  # both neighbours valid in ref
    assert tel["valid"][at].mean() > 0.98 and at.sum() > 0.9 * ref["valid"].sum()
    ok = at & tel["valid"]
    # the mapped boom columns are the run's own samples, linearly interpolated onto the grid of
    # the remaining frames (a fraction of a sample later): the same interpolation of the same
    # points; the motors' columns come from their frames on that grid
    for col, med, worst in (("x_m", 1e-9, 1e-9), ("z_m", 1e-9, 1e-9), ("phi1_rad", 1e-9, 1e-9),
                            ("theta1_rad", 1e-4, 1e-3), ("phi2_rad", 1e-4, 1e-3)):  # fmt: skip
        err = np.abs(tel[col][ok] - np.interp(t[ok], tr, ref[col]))
        assert np.median(err) < med and err.max() < worst, (col, np.median(err), err.max())
    a, b = analyze(ref).table, analyze(tel).table
    assert len(a) >= 5 and len(b) == len(a)
    np.testing.assert_allclose(b["t_td"], a["t_td"], atol=1e-3)
    assert np.nanmax(np.abs(b["kappa"] - a["kappa"])) < 0.01  # the grid's phase moves the fits


def test_mapping_on_every_command_that_reads_logs(mixed, tmp_path, capsys) -> None:
    m, f = mixed["mapping"], mixed["mixed"]
    code, out, err = run_cli(capsys, "strides", f, "--mapping", m, "-o", tmp_path / "s.csv",
                             "--no-progress", "--jobs", "1", "--no-verdicts")  # fmt: skip
    assert code == 0, err
    assert "1 file(s)" in out
    code, _, err = run_cli(capsys, "convert", f, "--mapping", m, "-o", tmp_path / "t.csv",
                           "--no-progress")  # fmt: skip
    assert code == 0, err
    for cmd in ("strides", "report", "export", "dashboard", "calibrate", "inertia", "convert",
                "info"):  # fmt: skip
        code, out, _ = run_cli_help(capsys, cmd)
        assert "--mapping" in out, cmd


def run_cli_help(capsys, cmd: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as ei:
        main([cmd, "--help"])
    out, err = capsys.readouterr()
    return int(ei.value.code or 0), out, err
