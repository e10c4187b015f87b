"""Run every benchmark in one go on this machine and rewrite docs/benchmarks.md.

Each bench/bench_*.py module exposes ``run(repeats: int) -> list[Result]`` (see bench/common.py):
our figure beside the reference measured in the same run, the target, and pass/short.

  python bench/run.py                 # all, median of 5 runs each
  python bench/run.py --only codec    # modules whose name contains 'codec'
  python bench/run.py --repeats 3 --no-write
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import os
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import Result, machine  # noqa: E402

DOC = HERE.parent / "docs" / "benchmarks.md"


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[path.stem] = mod  # so process pools can pickle the module's functions
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    if v != v:  # NaN: the benchmark could not measure this figure here (its note says why)
        return "not measurable here"
    a = abs(v)
    if a >= 1e5:
        return f"{v:,.0f}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


LOG_HEADING = "## Measurement log"
TABLE_HEAD = "| benchmark | ours | unit | reference | ratio | target | result | spread |"


def _row(r: Result) -> str:
    res = "—" if r.passed is None else ("pass" if r.passed else "short")
    ref = (
        f"{_fmt(r.reference)} ({r.reference_name})"
        if r.reference is not None
        else r.reference_name or "—"
    )
    ratio = f"{r.ratio:.2f}x" if r.ratio is not None else "—"
    return f"| {r.name} | {_fmt(r.ours)} | {r.unit} | {ref} | {ratio} | {r.target} | {res} | {r.spread} |"


def _earlier(text: str) -> tuple[dict[str, str], dict[str, str], list[str], list[str]]:
    """What a partial run keeps of the document: table rows and generated notes by benchmark
    name, the re-run lines, and the hand-written measurement log, which is never generated:
    every entry of the notes that is not one row's one-line note moves there, so no rewrite
    loses it."""
    rows: dict[str, str] = {}
    notes: dict[str, str] = {}
    reruns: list[str] = []
    log: list[str] = []
    lines = text.splitlines()
    if LOG_HEADING in lines:
        i = lines.index(LOG_HEADING)
        end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
        log = [ln for ln in lines[i + 1 : end]]
        lines = lines[:i] + lines[end:]
    for line in lines:
        if line.startswith("- re-run: "):
            reruns.append(line)
        elif line.startswith("| ") and not line.startswith(("| benchmark |", "|---")):
            rows[line.split(" | ")[0][2:]] = line
    entries: list[list[str]] = []
    section = ""
    for line in lines:
        if line.startswith("## "):
            section = line
        elif section == "## Notes" and line.strip():
            if line.startswith("- ") or not entries:
                entries.append([line])
            else:
                entries[-1].append(line)  # a continuation line of the entry
    moved: list[str] = []
    for e in entries:
        name = next((n for n in rows if e[0].startswith(f"- {n}: ")), None)
        if name is not None and len(e) == 1:
            notes[name] = e[0]
        else:
            moved += e
    log = moved + log
    return rows, notes, reruns, log


def write_doc(
    results: dict[str, list[Result]], errors: dict[str, str], seconds: float, partial: bool = False
) -> None:
    """Rewrite docs/benchmarks.md from ``results``. ``partial`` (``--only``): the rows and notes
    of the benchmarks not run are kept from the document, and a re-run line says which ran when.
    The hand-written measurement log is always kept (it is never generated)."""
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    old = DOC.read_text() if DOC.exists() else ""
    rows, notes, reruns, log = _earlier(old)
    if not partial:
        rows, notes, reruns = {}, {}, []
    for rs in results.values():
        for r in rs:
            rows[r.name] = _row(r)
            notes.pop(r.name, None)
            if r.note:
                notes[r.name] = f"- {r.name}: {r.note}"
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    if partial and results:
        reruns.append(f"- re-run: {', '.join(results)} on {now} (load average {load} at its end)")
    date_line = next((ln for ln in old.splitlines() if ln.startswith("- date: ")), None)
    if not partial or date_line is None:
        date_line = f"- date: {now}; " + (
            f"whole run {seconds:.0f} s"
            if seconds == seconds
            else "merged from several runs of this command"
        )
    load_line = next((ln for ln in old.splitlines() if ln.startswith("- load average ")), None)
    if not partial or load_line is None:
        load_line = (
            f"- load average (1/5/15 min) at the end of the run: {load} — figures are process CPU"
            " time where the benchmark says so, because wall time on a shared machine is noisy"
        )
    lines = [
        "# Benchmarks",
        "",
        "Regenerated by `python bench/run.py` (every figure below comes from one run of it; the",
        "reference beside each figure was measured in the same run, on the same data;",
        "`--only NAME` re-runs some and keeps the other rows).",
        "",
        f"- machine: {machine()}",
        date_line,
        *reruns,
        load_line,
        "",
        TABLE_HEAD,
        "|---|---|---|---|---|---|---|---|",
        *rows.values(),
    ]
    if notes:
        lines += ["", "## Notes", "", *notes.values()]
    if errors:
        lines += ["", "## Not measured in this run", ""]
        lines += [f"- `{m}`: {e}" for m, e in errors.items()]
    if log:
        lines += ["", LOG_HEADING, "", *(ln for ln in log if ln.strip())]
    plots = sorted(p.name for p in DOC.parent.glob("bench_*.png"))
    if plots:
        lines += ["", "## Scaling curves", ""] + [f"![{p}]({p})" for p in plots]
    DOC.write_text("\n".join(lines).rstrip("\n").replace("\n\n\n", "\n\n") + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", default="", help="run only modules whose name contains this")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--no-write", action="store_true", help="print, don't rewrite docs/benchmarks.md"
    )
    ap.add_argument("--json", type=Path, help="also write all results as JSON here")
    ap.add_argument(
        "--from-json",
        type=Path,
        nargs="+",
        help="write the document from earlier --json outputs (merged, later files win) instead of running",
    )
    a = ap.parse_args()
    if a.from_json:
        merged: dict[str, list[Result]] = {}
        for f in a.from_json:
            for mod, rows in json.loads(f.read_text()).items():
                merged[mod] = [Result(**{k: v for k, v in r.items() if k != "ratio"}) for r in rows]
        write_doc(dict(sorted(merged.items())), {}, float("nan"))
        print(f"wrote {DOC}")
        return 0
    results: dict[str, list[Result]] = {}
    errors: dict[str, str] = {}
    t0 = time.perf_counter()
    for path in sorted(HERE.glob("bench_*.py")):
        if a.only not in path.stem:
            continue
        print(f"== {path.stem}", flush=True)
        try:
            mod = _load(path)
            if not hasattr(mod, "run"):
                errors[path.stem] = "has no run() entry point"
                continue
            rs = mod.run(repeats=a.repeats)
            results[path.stem] = rs
            for r in rs:
                print(
                    f"   {r.name}: {_fmt(r.ours)} {r.unit}  ref {_fmt(r.reference)}  {r.target}  {r.passed}"
                )
        except Exception as e:  # one failing benchmark must not hide the others
            errors[path.stem] = f"{type(e).__name__}: {e}"
            traceback.print_exc()
    seconds = time.perf_counter() - t0
    if a.json:
        a.json.write_text(
            json.dumps({k: [r.to_dict() for r in v] for k, v in results.items()}, indent=1)
        )
    if not a.no_write:
        write_doc(results, errors, seconds, partial=bool(a.only))
        print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
