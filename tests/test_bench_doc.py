"""docs/benchmarks.md as bench/run.py rewrites it: a partial run (``--only``) replaces its own
rows and notes and keeps the others; no rewrite loses the hand-written measurement log."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DOC = """# Benchmarks

- machine: somewhere
- date: 2026-12-14 22:50 UTC; merged from several runs of this command
- load average (1/5/15 min) at the end of the run: 2.5/1.9/1.6 — noisy

| benchmark | ours | unit | reference | ratio | target | result | spread |
|---|---|---|---|---|---|---|---|
| decode: frames/s | 100 | frames/s | — | — | >= 10 | pass |  |
| webui page update rate | 24.61 | Hz | — | — | >= 20 | pass |  |

## Notes

- decode: frames/s: the codec's note
- webui, 2026-12-23 (issue 15), measured by hand: **17.6 Hz**
  against 12.2 Hz, over two lines
- webui page update rate: the old note
"""


def _run_module(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "bench"))  # run.py imports bench/common.py
    spec = importlib.util.spec_from_file_location("bench_run_under_test", ROOT / "bench" / "run.py")
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def test_a_partial_run_keeps_the_other_rows_and_every_hand_written_entry(tmp_path, monkeypatch):
    run = _run_module(monkeypatch)
    from common import Result

    doc = tmp_path / "benchmarks.md"
    doc.write_text(DOC)
    monkeypatch.setattr(run, "DOC", doc)
    new = Result("webui page update rate", 31.06, "Hz", target=">= 30", passed=True, note="new")
    run.write_doc({"bench_webui": [new]}, {}, float("nan"), partial=True)
    text = doc.read_text()
    assert "| decode: frames/s | 100 |" in text  # not re-run: kept
    assert "| webui page update rate | 31.06 | Hz |" in text and "24.61" not in text
    assert "- webui page update rate: new" in text and "the old note" not in text
    assert "- decode: frames/s: the codec's note" in text
    assert "- re-run: bench_webui on " in text
    assert "2026-12-14 22:50 UTC" in text and "2.5/1.9/1.6" in text  # the whole run's lines
    # the hand-written entry, both lines, now under the log heading
    log = text.split("## Measurement log", 1)[1]
    assert "- webui, 2026-12-23 (issue 15), measured by hand: **17.6 Hz**" in log
    assert "  against 12.2 Hz, over two lines" in log
    assert text.count("17.6 Hz") == 1

    # a whole run replaces every row and note, and keeps the log
    run.write_doc({"bench_webui": [new]}, {}, 12.0)
    text = doc.read_text()
    assert "decode: frames/s" not in text.split("## Measurement log")[0]
    assert "- re-run:" not in text and "whole run 12 s" in text
    assert "  against 12.2 Hz, over two lines" in text.split("## Measurement log", 1)[1]
