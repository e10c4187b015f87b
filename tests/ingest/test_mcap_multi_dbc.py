"""A recording of a profile made of several DBC files carries each file and rebuilds the profile."""

from __future__ import annotations

import json

import numpy as np

import jerboa_lab
from jerboa_lab.cli import main
from jerboa_lab.model.profile import load_profile
from tests.model.test_profile_general import two_dbc_profile


def test_a_two_dbc_recording_rebuilds_its_profile(tmp_path):
    (tmp_path / "prof").mkdir()
    prof_path = two_dbc_profile(tmp_path / "prof")
    rec = tmp_path / "run.mcap"
    assert main(["sim", "--profile", str(prof_path), "--duration", "2", "-o", str(rec),
                 "--no-progress"]) == 0  # fmt: skip
    from mcap.reader import make_reader  # the format's own reader, not ours

    with rec.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    names = json.loads(meta["jerboa.profile"]["dbc_attachments"])
    assert names == ["motors.dbc", "boom.dbc"]
    for name in names:  # each file's own bytes, not one joined blob
        assert attachments[name] == (prof_path.parent / name).read_bytes()
    rebuilt = jerboa_lab.load(rec)  # no profile given: the embedded one
    given = jerboa_lab.load(rec, profile=load_profile(prof_path))
    assert rebuilt.meta.profile_hash == given.meta.profile_hash == load_profile(prof_path).hash
    assert len(rebuilt) > 500
    for col in ("x_m", "z_m", "theta1_rad", "phi2_rad"):
        np.testing.assert_array_equal(rebuilt.columns[col], given.columns[col])
