"""``jerboa-lab fidelity``: the proposition table for one body."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_fidelity_table_for_the_vertical_body(tmp_path, capsys) -> None:
    from jerboa_lab.cli import main

    out = tmp_path / "f.md"
    code = main(["fidelity", "--bodies", "vertical", "--point", "", "--duration", "12",
                 "--no-progress", "-o", str(out)])  # fmt: skip
    assert code == 0
    text = out.read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| vertical")]
    size = next(ln for ln in rows if "cycle size" in ln)
    assert all(ln.count("|") == 10 for ln in rows)  # no stray pipes: one cell per column
    assert "T yes" in size  # the corrected template's |x|_TD within 5 % (test_vertical)
    speed = next(ln for ln in rows if "MBHop speed" in ln)
    assert "n/a" in speed  # x locked on the vertical body
    assert main(["fidelity", "-o", str(out), "--bodies", "vertical"]) == 1  # exists: no --force
