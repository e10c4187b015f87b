"""What every command shares: the overwrite rule, progress on stderr, naming the inputs that failed.

The rule (docs/cli.md): a command never replaces an existing output unless given ``--force``;
progress goes to stderr only, so stdout stays parseable; a command over several inputs names
each failing or empty one, builds from the rest and exits 2 (partial).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_ERROR, EXIT_PARTIAL, EXIT_INTERNAL = 0, 1, 2, 3


def add_force(p: argparse.ArgumentParser, what: str = "the output") -> None:
    p.add_argument(
        "-f", "--force", action="store_true", help=f"replace {what} if it exists (default: refuse)"
    )


def add_no_progress(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-progress", action="store_true", help="no progress bars (on stderr)")


def refuse_existing(path: str | Path, force: bool) -> None:
    """The overwrite rule: an existing ``path`` is replaced only with ``--force``."""
    from jerboa_lab.errors import OutputExistsError

    p = Path(path)
    if p.exists() and not force:
        raise OutputExistsError(p, "pass --force to replace it, or choose another name")


def bar(total: float | None, desc: str, enabled: bool, unit: str = "it", **kw: Any) -> Any:
    """A tqdm bar on stderr (never stdout)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr, **kw)


class Stages:
    """A bar over the named steps of a command (stacking, averaging, rendering ...)."""

    def __init__(self, names: Sequence[str], desc: str, enabled: bool):
        # shown once the command has run 1 s: quick runs (and their errors) stay one line
        self._bar = bar(
            len(names), desc, enabled, unit="step", bar_format="{desc} ({n}/{total})", delay=1.0
        )
        self._desc = desc

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        self._bar.set_description_str(f"{self._desc}: {name}", refresh=False)
        yield
        self._bar.update()

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Stages:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _hint(msg: str, args: argparse.Namespace) -> str:
    """The flag a CLI user can change, added to a library message that cannot name it."""
    if getattr(args, "events", None) == "robot" and "robot events need" in msg:
        return msg + " (run without --events robot)"
    return msg


def name_inputs(results: Sequence[Any], args: argparse.Namespace) -> list[str]:
    """Print each failing or empty input on stderr, path once; return the lines (for outputs)."""
    lines = []
    for r in results:
        if r.error:
            lines.append(f"{r.path}: skipped: {_hint(r.error, args)}")
        for w in r.warnings:
            lines.append(f"{r.path}: warning: {w}")
    for line in lines:
        print(f"jerboa-lab: {line}", file=sys.stderr)
    return lines


def batch_exit(results: Sequence[Any]) -> int:
    """0 when every input gave strides cleanly, 1 when none gave any, else 2 (partial)."""
    bad = [r for r in results if r.error or r.warnings]
    some = any(r.table is not None and len(r.table) for r in results)
    if not bad:
        return EXIT_OK
    return EXIT_PARTIAL if some else EXIT_ERROR
