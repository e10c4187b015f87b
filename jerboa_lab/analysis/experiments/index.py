"""The index page of ``jerboa-lab experiment all``: every experiment of one run on one page.

Why: a reviewer wants the whole reproduction at a glance, each figure with the paper's statement
beside the measured one and whether they agree, and how big and how long the run was. The claim
rows are read back from the files each experiment wrote (``NAME.csv``, the title from
``NAME.md``), never passed around or re-typed, so the index shows exactly what the experiment
pages show. Writes ``DIR/index.html`` (thumbnails linking to each ``NAME.html``) and
``DIR/index.md`` (thumbnails linking to each ``NAME.png``, names to ``NAME.md``: the markdown
index stays valid where the HTML pages are not kept, as in ``docs/experiments/``).
"""

from __future__ import annotations

import csv
import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from jerboa_lab.analysis.experiments.core import ClaimRow, markdown_table

__all__ = ["IndexEntry", "index_paths", "read_claim_rows", "read_title", "write_index"]


@dataclass(frozen=True)
class IndexEntry:
    """One experiment of the run: how long it took and how big it was (what its files omit)."""

    name: str
    wall_s: float  # wall time of the experiment: simulation, analysis and its files
    recordings: int  # recordings analysed
    skipped: int = 0  # recordings that failed to load or analyse (named on stderr)
    duration_s: float | None = None  # simulated seconds a run (None: the lab's logs)
    seeds: int | None = None  # runs per condition (None: the lab's logs)
    error: str = ""  # why the experiment wrote no outputs ("" when it did)

    @property
    def size_text(self) -> str:
        """``N runs of S s (K seeds a condition)``, or ``N recordings`` for ``--logs``."""
        if self.duration_s is None:
            text = f"{self.recordings} recording{'s' if self.recordings != 1 else ''}"
        else:
            seeds = f", {self.seeds} seed{'s' if self.seeds != 1 else ''} a condition"
            runs = f"{self.recordings} run{'s' if self.recordings != 1 else ''}"
            text = f"{runs} of {self.duration_s:g} s" + (seeds if self.seeds is not None else "")
        return text + (f", {self.skipped} skipped" if self.skipped else "")


def index_paths(out_dir: str | Path) -> list[Path]:
    """The files :func:`write_index` writes in ``out_dir``."""
    d = Path(out_dir)
    return [d / "index.html", d / "index.md"]


def read_claim_rows(out_dir: str | Path, name: str) -> list[ClaimRow]:
    """The claim rows experiment ``name`` wrote to ``out_dir/NAME.csv``."""
    with (Path(out_dir) / f"{name}.csv").open(newline="", encoding="utf-8") as f:
        return [
            ClaimRow(**{k: (row.get(k) or "") for k in ClaimRow.__dataclass_fields__})
            for row in csv.DictReader(f)
        ]


def read_title(out_dir: str | Path, name: str) -> str:
    """The title on the first line of ``out_dir/NAME.md`` (``# title``), else the name."""
    try:
        first = (Path(out_dir) / f"{name}.md").read_text(encoding="utf-8").splitlines()[0]
    except (OSError, IndexError):
        return name
    return first.lstrip("#").strip() or name


def _agreement(rows: Sequence[ClaimRow]) -> str:
    n_yes = sum(r.agrees == "yes" for r in rows)
    return f"{n_yes}/{len(rows)}"


def _wall(s: float) -> str:
    return f"{s:.0f} s" if math.isfinite(s) and s >= 10 else f"{s:.1f} s"


def write_index(
    out_dir: str | Path,
    entries: Sequence[IndexEntry],
    *,
    total_wall_s: float,
    source: str = "the simulator",
    thumb_px: int = 360,
) -> list[Path]:
    """Write ``index.html`` and ``index.md`` for ``entries`` (in order) into ``out_dir``.

    Each entry without an ``error`` must have written its files there (``NAME.png``,
    ``NAME.csv``, ``NAME.md``): the claim rows and title are read from them.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    page, md = index_paths(d)
    done = [e for e in entries if not e.error]
    rows = {e.name: read_claim_rows(d, e.name) for e in done}
    titles = {e.name: read_title(d, e.name) for e in done}
    all_rows = [r for rs in rows.values() for r in rs]
    n_yes = sum(r.agrees == "yes" for r in all_rows)
    lead = (
        f"{len(done)} of {len(entries)} experiments ran on {source} in {_wall(total_wall_s)} "
        f"wall time; the measurement agrees with {n_yes} of the paper's {len(all_rows)} "
        "statements"
        + (
            " (the rest partly or not: each table's note and docs/experiments.md say why)."
            if n_yes < len(all_rows)
            else "."
        )
    )

    # markdown
    out = ["# The paper's experiments: index", "", lead, ""]
    out += ["| experiment | agrees | size | wall time |", "|---|---|---|---|"]
    for e in entries:
        agrees = f"failed: {e.error}" if e.error else _agreement(rows[e.name])
        link = e.name if e.error else f"[{e.name}](#{e.name})"
        out.append(f"| {link} | {agrees.replace('|', '/')} | {e.size_text} | {_wall(e.wall_s)} |")
    for e in done:
        out += ["", f'<a id="{e.name}"></a>', f"## {titles[e.name]} (`{e.name}`)", ""]
        out += [f"[![{e.name}]({e.name}.png)]({e.name}.png)", ""]
        out += [f"{e.size_text}, {_wall(e.wall_s)}; table: [{e.name}.md]({e.name}.md)", ""]
        out.append(markdown_table(rows[e.name]).rstrip("\n"))
    md.write_text("\n".join(out) + "\n", encoding="utf-8")

    # html
    esc = html.escape

    def summary_row(e: IndexEntry) -> str:
        name = esc(e.name)
        link = name if e.error else f'<a href="#{name}">{name}</a>'
        agrees = esc("failed: " + e.error) if e.error else _agreement(rows[e.name])
        return (
            f"<tr><td>{link}</td><td>{agrees}</td><td>{esc(e.size_text)}</td>"
            f"<td>{_wall(e.wall_s)}</td></tr>"
        )

    summary = "".join(summary_row(e) for e in entries)
    head = "".join(f"<th>{k}</th>" for k in ("quantity", "paper", "measured", "agrees", "note"))
    sections = []
    for e in done:
        body = "".join(
            f'<tr class="agrees-{esc(r.agrees)}">'
            + "".join(
                f"<td>{esc(v)}</td>" for v in (r.quantity, r.paper, r.measured, r.agrees, r.note)
            )
            + "</tr>"
            for r in rows[e.name]
        )
        sections.append(
            f'<section id="{esc(e.name)}"><h2>{esc(titles[e.name])} ({esc(e.name)})</h2>'
            f'<a href="{esc(e.name)}.html"><img class="thumb" width="{thumb_px}" '
            f'src="{esc(e.name)}.png" alt="{esc(e.name)} figure"></a>'
            f'<p>{esc(e.size_text)}, {_wall(e.wall_s)}; the page: <a href="{esc(e.name)}.html">'
            f"{esc(e.name)}.html</a></p><table><tr>{head}</tr>{body}</table></section>"
        )
    page.write_text(
        f"""<!doctype html>
<html><head><meta charset="utf-8"><title>The paper's experiments: index</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}
table{{border-collapse:collapse;font-size:13px;width:100%;table-layout:fixed;margin:.5em 0}}
td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top;
overflow-wrap:anywhere}}img.thumb{{max-width:100%;border:1px solid #ddd}}
tr.agrees-no td{{background:#fbe9e7}}tr.agrees-partly td{{background:#fff8e1}}</style>
</head><body>
<h1>The paper's experiments: index</h1>
<p>{esc(lead)}</p>
<table><tr><th>experiment</th><th>agrees</th><th>size</th><th>wall time</th></tr>{summary}</table>
{"".join(sections)}
</body></html>
""",
        encoding="utf-8",
    )
    return [page, md]
