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
    if "no frame of the robot profile's messages" in msg and not getattr(args, "profile", None):
        return msg + "; a robot of your own: --profile ITS.toml (docs/describe-your-robot.md)"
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


def add_log_inputs(p: argparse.ArgumentParser, *, body: bool = True) -> None:
    """``--mapping`` (and, with ``body``, ``--set`` and ``--no-sidecar``) for commands that read logs."""
    p.add_argument(
        "--mapping", metavar="FILE",
        help="mapping file: which MCAP topic fields feed which telemetry columns, for decoded "
             "signals (docs/recording-format.md); CAN frame channels of the same file are read too",
    )  # fmt: skip
    if not body:
        return
    p.add_argument(
        "--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
        help="a body parameter the log lacks, repeatable: any profile key "
             "(robot.com_offset_m=[-0.01,0]) or session.tail_mass_kg / session.com_offset_m / "
             "session.body (as an MCAP's session declares them); wins over LOG.jerboa.toml",
    )  # fmt: skip
    p.add_argument(
        "--no-sidecar", action="store_true",
        help="ignore the sidecar file LOG.jerboa.toml beside each log (docs/cli.md)",
    )  # fmt: skip


def log_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--set`` items as dotted keys -> values."""
    from jerboa_lab.ingest.bodyparams import parse_set

    return parse_set(getattr(args, "settings", None) or [])


def job_inputs(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`~jerboa_lab.analysis.batch.StrideJob` fields of :func:`add_log_inputs`."""
    return {
        "mapping": getattr(args, "mapping", None),
        "settings": tuple(log_settings(args).items()),
        "sidecar": not getattr(args, "no_sidecar", False),
    }


def load_log(args: argparse.Namespace, path: str | Path, **kw: Any) -> Any:
    """``jerboa_lab.load`` with the command's ``--profile``, ``--mapping``, ``--set`` and sidecar."""
    import jerboa_lab

    kw.setdefault("progress", not getattr(args, "no_progress", True))
    kw.setdefault("require", True)  # a log the analysis cannot use is an error, named
    return jerboa_lab.load(
        path,
        profile=getattr(args, "profile", None),
        mapping=getattr(args, "mapping", None),
        settings=log_settings(args),
        sidecar=not getattr(args, "no_sidecar", False),
        **kw,
    )


def log_profile(args: argparse.Namespace, path: str | Path | None = None) -> Any:
    """The command's ``--profile`` with the ``--set`` keys (and ``path``'s sidecar) applied."""
    from jerboa_lab.ingest.bodyparams import body_parameters
    from jerboa_lab.model.profile import load_profile

    sidecar = path is not None and not getattr(args, "no_sidecar", False)
    params = body_parameters(path or "", log_settings(args), sidecar=sidecar)
    return load_profile(getattr(args, "profile", None), overrides=params.get("profile") or None)


def describe_body_parameters(bp: dict[str, Any]) -> str:
    """``robot.com_offset_m = [0.004, 0.01] (--set), session.tail_mass_kg = 0.12 (run.log.jerboa.toml)``."""
    if not bp:
        return ""
    origin = bp.get("from", {})
    parts = []
    for key, value in (bp.get("set") or {}).items():
        src = str(origin.get(key) or "")
        where = src if src in ("", "--set") else Path(src).name
        parts.append(f"{key} = {value}" + (f" ({where})" if where else ""))
    return ", ".join(parts)
