"""Ingest: every source of CAN frames (live bus, CAN logs, MCAP) into the telemetry table.

Notebook use::

    import jerboa_lab
    tel = jerboa_lab.load("run.mcap")          # or .log .asc .blf .trc .csv (.gz)
    df = tel.to_pandas()

    from jerboa_lab.ingest import read_frames
    frames, info = read_frames("run.asc")      # raw frames as arrays + channels, problems

Live use (see :class:`jerboa_lab.ingest.livebus.LiveBusSource`)::

    from jerboa_lab.ingest import open_source
    with open_source("socketcand:127.0.0.1:29536", profile=None) as src:
        tel = src.telemetry_window(5.0)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jerboa_lab.errors import InputFormatError

if TYPE_CHECKING:
    import numpy as np

    from jerboa_lab.ingest.sources import Source
    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.model.telemetry import Telemetry

__all__ = ["ReadInfo", "load", "open_source", "read_frames", "file_kind"]


@dataclass
class ReadInfo:
    """What a file held besides its frames."""

    path: str
    format: str  # "mcap", "candump", "asc", "blf", "trc", "csv"
    channels: list[str] = field(default_factory=list)  # CAN channels (logs) or MCAP topics
    channel_index: np.ndarray | None = None  # per frame, into ``channels`` (CAN logs)
    truncated: bool = False
    recovered: str | None = None  # how much of a truncated/damaged file was read
    problems: list[str] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    profile: Any = None  # the profile a recording carries (MCAP attachments), if any
    raw: Any = None  # the reader's own result (LogInfo or the MCAP reader's result)

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "format": self.format,
            "channels": list(self.channels),
            "truncated": self.truncated,
            "recovered": self.recovered,
            "problems": list(self.problems),
            "metadata": {k: str(v) for k, v in self.metadata.items()},
        }


def file_kind(path: str | Path) -> str:
    """'mcap' or 'canlog' by suffix; InputFormatError otherwise."""
    from jerboa_lab.ingest.canlog import is_can_log

    if Path(path).suffix.lower() == ".mcap":
        return "mcap"
    if is_can_log(path):
        return "canlog"
    raise InputFormatError(
        f"{path}: unknown file type {Path(path).suffix or '(no suffix)'}; "
        "known: .mcap .log .asc .blf .trc .csv (and .gz of the text formats)"
    )


def _read_mcap(path: Path, profile: Any, mapping: Any, progress: bool) -> Any:
    """Any MCAP (ours, third-party CAN frames, mapped signals) through ``ingest.mcap.read_mcap``."""
    from jerboa_lab.ingest.mcap import read_mcap
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile) if profile is not None else None
    progress = progress and path.stat().st_size > 20e6  # a bar only where reading takes a while
    return read_mcap(path, profile=prof, mapping=mapping, progress=progress)


def _flat_metadata(md: Any) -> dict[str, str]:
    """MCAP metadata records ({record: {key: value}}) as 'record.key' strings, minus bulk keys."""
    out: dict[str, str] = {}
    for rec, d in (md or {}).items():
        if not isinstance(d, dict):
            out[str(rec)] = str(d)
            continue
        for k, v in d.items():
            if not str(k).startswith("calibration."):
                out[f"{rec}.{k}"] = str(v)
    return out


def _mcap_profile(res: Any, problems: list[str]) -> Any:
    """The profile an MCAP carries (our recordings embed DBC + calibration), or None."""
    p = getattr(res, "profile", None)
    rec = getattr(res, "recording", None)
    if p is None and rec is not None:
        p = rec.profile
    if callable(p):
        try:
            return p()
        except Exception as e:  # no or damaged embedded profile: the caller uses the default
            problems.append(f"embedded profile not usable ({e}); using the default profile")
            return None
    return p


def _mcap_info(path: Path, res: Any, want_profile: bool) -> ReadInfo:
    topics = list(getattr(res, "topics", None) or [])
    if not topics:
        topics = list(getattr(res, "json_topics", None) or [])
    problems = [str(p) for p in (getattr(res, "problems", None) or [])]
    total, got = getattr(res, "bytes_total", 0), getattr(res, "bytes_recovered", 0)
    truncated = bool(getattr(res, "truncated", False))
    recovered = (
        f"{got} of {total} bytes ({100.0 * got / total:.1f} %)" if truncated and total else None
    )
    return ReadInfo(
        path=str(path),
        format="mcap",
        channels=[str(t) for t in topics],
        truncated=truncated,
        recovered=recovered,
        problems=problems,
        metadata=_flat_metadata(getattr(res, "metadata", None)),
        profile=_mcap_profile(res, problems) if want_profile else None,
        raw=res,
    )


def read_frames(
    path: str | Path,
    *,
    profile: Any = None,
    progress: bool = False,
    mapping: Any = None,
    strict: bool = False,
) -> tuple[FrameBatch, ReadInfo]:
    """All raw CAN frames of a file (MCAP or CAN log) and what else it held.

    Damage is reported in ``problems`` (and ``truncated``), not raised; ``strict=True`` makes a
    damaged or cut line of a CAN log an :class:`InputFormatError` instead (all-or-nothing).
    """
    from jerboa_lab.model.frames import FrameBatch

    path = Path(path)
    if not path.exists():
        raise InputFormatError(f"{path}: no such file")
    if file_kind(path) == "mcap":
        res = _read_mcap(path, profile, mapping, progress)
        frames = getattr(res, "frames", None)
        info = _mcap_info(path, res, want_profile=profile is None)
        return (frames if frames is not None else FrameBatch.empty()), info
    from jerboa_lab.ingest.canlog import read_log

    frames, li = read_log(path, progress=progress, strict=strict)
    info = ReadInfo(
        path=str(path),
        format=li.format,
        channels=li.channels,
        channel_index=li.channel_index,
        truncated=li.truncated,
        recovered=(
            f"{li.frames} frames, lines 1-{li.truncated_line.lineno - 1}"
            if li.truncated_line is not None
            else None
        ),
        problems=li.problems,
        raw=li,
    )
    return frames, info


def _release_frames(obj: Any, depth: int = 0) -> None:
    """Replace the frame batches a reader result keeps (``.frames``, nested) by empty ones."""
    from jerboa_lab.model.frames import FrameBatch

    if obj is None or depth > 2:
        return
    for name in ("recording", "raw"):
        _release_frames(getattr(obj, name, None), depth + 1)
    if isinstance(getattr(obj, "frames", None), FrameBatch):
        with contextlib.suppress(AttributeError, TypeError):  # frozen result: nothing to free
            obj.frames = FrameBatch.empty()


def load(
    path: str | Path,
    *,
    profile: Any = None,
    rate_hz: float | None = None,
    mapping: Any = None,
    progress: bool = False,
    strict: bool = False,
    settings: Mapping[str, Any] | None = None,
    sidecar: bool = True,
    require: bool | str | Iterable[str] = "frames",
) -> Telemetry:
    """The telemetry table of a log: MCAP (ours, ROS 2 CAN frames, or mapped signals) or a CAN log.

    ``profile``: a profile name/path/object; default: the profile the recording carries, else
    ``jerboa-boom-v1``. ``mapping``: a mapping file for MCAPs that carry decoded signals; an
    MCAP with both CAN frame channels and mapped topics gives one table (frames through the
    profile, the mapped columns from their topics). ``strict``: a damaged or cut CAN-log line
    raises instead of being skipped and reported.

    ``settings`` (dotted keys -> values, ``--set``) and the log's sidecar file
    ``<log>.jerboa.toml`` (``sidecar=False`` ignores it) supply body parameters a log's metadata
    lacks (:mod:`jerboa_lab.ingest.bodyparams`); what was applied is in
    ``meta.extra["body_parameters"]`` and profile keys also in ``meta.extra["profile_overrides"]``
    (the stride analysis applies them to its profile).

    ``require``: ``"frames"`` (default) raises :class:`~jerboa_lab.errors.NoMatchingFramesError`
    when no frame matches the profile (never an empty table) and notes a quantity the analysis
    needs that never arrived in ``meta.extra["missing_quantities"]`` (``columns``,
    ``message``); ``True`` also raises :class:`~jerboa_lab.errors.MissingQuantityError` for it
    (what the analysis commands use; :func:`jerboa_lab.ingest.coverage.check_telemetry`); a
    list of column names checks those quantities only (``("phi1_rad", "phi2_rad")`` for the
    hanging test); ``False`` checks nothing.
    """
    from jerboa_lab.ingest.bodyparams import apply_session, body_parameters
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile

    path = Path(path)
    params = body_parameters(path, settings, sidecar=sidecar) if path.exists() else {}
    overrides = params.get("profile") or None
    frames, info = read_frames(
        path, profile=profile, progress=progress, mapping=mapping, strict=strict
    )
    tel = getattr(info.raw, "telemetry", None) if info.format == "mcap" else None
    base = profile if profile is not None else info.profile
    if base is None and tel is not None:
        base = getattr(info.raw, "profile", None)
    prof = load_profile(base, overrides=overrides)
    if tel is None or len(frames):
        if not len(frames) and info.format == "mcap":
            hint = "" if mapping else " (an MCAP of decoded signals needs --mapping FILE)"
            raise InputFormatError(f"{path}: no CAN frames found{hint}")
        mapped = tel
        split = prof.codec.split(frames)
        del frames
        # the reader's result holds the batch too: free it before converting
        _release_frames(info.raw)
        tel = frames_to_telemetry(split, prof, source=str(path), rate_hz=rate_hz)
        del split
        if mapped is not None:
            _merge_mapped(tel, getattr(info.raw, "signals", {}), mapped, prof)
    extra = tel.meta.extra
    extra.setdefault("format", info.format)
    rec = getattr(info.raw, "recording", None) or info.raw
    events = getattr(rec, "events", None)
    if events:  # GainSet/GainAck/EStop and the dashboard's trial markers and notes
        extra.setdefault("events", list(events))
    if info.truncated:
        extra["truncated"] = True
    if info.problems:
        extra.setdefault("problems", list(info.problems))
    metadata = {k: str(v) for k, v in info.metadata.items()}
    if params:
        replaced = apply_session(metadata, params)
        extra["body_parameters"] = {
            "set": dict(params["given"]),
            "from": params["from"],
            "replaced_metadata": replaced,
        }
        if overrides:
            extra["profile_overrides"] = dict(overrides)
    if metadata:
        extra.setdefault("recording_metadata", metadata)
    if info.channels:
        extra.setdefault("channels", list(info.channels))
    _seed_gains_at_start(tel, info.metadata, prof)
    if require:
        from jerboa_lab.ingest.coverage import check_telemetry

        if require == "frames":
            from jerboa_lab.errors import MissingQuantityError

            try:
                check_telemetry(tel, prof, str(path))
            except MissingQuantityError as e:
                extra["missing_quantities"] = {"columns": list(e.missing), "message": str(e)}
        elif require is True:
            check_telemetry(tel, prof, str(path))
        else:
            check_telemetry(tel, prof, str(path), need=tuple(require))
    return tel


def _merge_mapped(tel: Telemetry, signals: Mapping[str, Any], mapped: Telemetry, prof: Any) -> None:
    """The mapped topics' columns onto the frames' grid (one MCAP holding both): each mapped
    column (and the velocity differentiated from it) replaces the frames' one, and ``valid``
    needs the frames' groups that still feed the analysis plus the mapped columns."""
    import numpy as np

    from jerboa_lab.ingest.coverage import ANALYSIS_QUANTITIES
    from jerboa_lab.model.convert import signals_to_telemetry
    from jerboa_lab.model.telemetry import empty_column

    n = len(tel)
    if not n or not signals:
        return
    m = signals_to_telemetry(
        signals, prof, source=tel.meta.source, t0_unix=tel.meta.t0_unix, rate_hz=tel.meta.rate_hz
    )
    derived = {"x_m": "xdot_mps", "z_m": "zdot_mps", "phi1_rad": "phi1dot_radps"}
    cols = set(signals) | {d for s, d in derived.items() if s in signals and d not in signals}
    k = min(n, len(m))
    c = tel.columns
    for name in sorted(cols):
        col = empty_column(name, n)
        col[:k] = m.columns[name][:k]
        c[name] = col

    def fin(name: str) -> np.ndarray:
        return np.isfinite(np.asarray(c[name], np.float64))

    boom = ("x_m", "z_m", "phi1_rad")
    vb = np.asarray(c["valid_boom"], bool)
    if any(b in signals for b in boom):
        vb = np.logical_and.reduce([fin(b) if b in signals else vb for b in boom])
    c["valid_boom"] = vb
    motors = [
        np.asarray(v, bool)
        for name, v in c.items()
        if name.startswith("valid_") and name != "valid_boom"
    ]
    both = "theta1_rad" in signals and "phi2_rad" in signals
    ok = vb & (np.logical_and.reduce(motors) if motors and not both else True)
    for q in ANALYSIS_QUANTITIES:
        ok = ok & fin(q)
    c["valid"] = ok
    for name, count in m.meta.frame_counts.items():
        tel.meta.frame_counts[name] = count
    tel.meta.extra["mapping"] = mapped.meta.extra.get("mapping")
    tel.meta.extra["mapped_columns"] = sorted(signals)
    tel.meta.extra["mixed_with_frames"] = True


def _seed_gains_at_start(tel: Telemetry, metadata: dict[str, Any], prof: Any) -> None:
    """Gain columns before the robot's first report of each gain: the gains at start that the
    recording's session metadata declares (``<record>.gains``, a JSON object, as ``sim``
    writes), instead of NaN. Only known gains with finite values are used (a recording may
    predate the profile's present bounds, so they are not applied);
    ``meta.extra["gains_at_start"]`` says which key they came from."""
    import json
    import math

    import numpy as np

    key = next((k for k in metadata if k.endswith("session.gains")), None)
    if key is None:
        return
    try:
        declared = json.loads(str(metadata[key]))
    except ValueError:
        return
    if not isinstance(declared, dict):
        return
    seeded = []
    for name, value in declared.items():
        col, spec = f"gain_{name}", prof.gains.get(name)
        if spec is None or col not in tel.columns or not isinstance(value, (int, float)):
            continue
        v = float(value)
        if not math.isfinite(v):
            continue
        arr = np.asarray(tel.columns[col], np.float64)
        first = np.flatnonzero(np.isfinite(arr))
        k = int(first[0]) if first.size else len(arr)
        if k == 0:
            continue
        if k < len(arr) and math.isclose(arr[k], v, rel_tol=1e-6, abs_tol=1e-9):
            v = float(arr[k])  # the same gain as the bus carries it (float32): no false change
        if not arr.flags.writeable:
            arr = arr.copy()
        arr[:k] = v
        tel.columns[col] = arr
        seeded.append(name)
    if seeded:
        tel.meta.extra["gains_at_start"] = {"from": key, "gains": seeded}


def open_source(spec: str | Path, **kwargs: Any) -> Source:
    """A :class:`~jerboa_lab.ingest.sources.Source` for a file or an ``INTERFACE:CHANNEL`` bus."""
    from jerboa_lab.ingest.sources import open_source as _open

    return _open(spec, **kwargs)
