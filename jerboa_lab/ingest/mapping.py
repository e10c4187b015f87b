"""Mapping files: which field of which third-party MCAP topic feeds which telemetry column.

A third-party MCAP that already carries decoded physical signals (JSON, protobuf or ROS 2
messages) is turned into the telemetry table through a small TOML file (see
``examples/mapping-decoded.toml`` and docs/recording-format.md, "Mapping files")::

    [defaults]
    time = "log_time"          # log_time | publish_time | a field path such as "header.stamp"
    time_scale = 1.0           # seconds per unit when the time field is a plain number

    [[signal]]
    topic = "/robot/boom"      # MCAP topic
    field = "height"           # field path: dotted names, [i] list indices: "joints[2].position"
    column = "z_m"             # telemetry column (docs/telemetry.md)
    scale = 1.0                # column = value * scale + offset
    offset = 0.0
    time = "stamp"             # optional per-signal override of [defaults].time

Every error is a :class:`~jerboa_lab.errors.ConfigError` naming the file, the entry and the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError

TIME_SOURCES = ("log_time", "publish_time")
_PATH_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")

FieldPath = tuple[str | int, ...]


def parse_field_path(text: str) -> FieldPath:
    """``"a.b[2].c"`` -> ``("a", "b", 2, "c")``; raises ValueError on bad syntax."""
    out: list[str | int] = []
    pos = 0
    text = text.strip()
    if not text:
        raise ValueError("empty field path")
    while pos < len(text):
        if out and text[pos] == ".":
            pos += 1
        m = _PATH_TOKEN.match(text, pos)
        if m is None:
            raise ValueError(f"bad field path {text!r} at character {pos + 1}")
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    return tuple(out)


def get_field(obj: Any, path: FieldPath) -> Any:
    """Follow a field path into nested dicts/lists; raises KeyError naming the missing step."""
    cur = obj
    for step in path:
        try:
            cur = cur[step]
        except (KeyError, IndexError, TypeError):
            raise KeyError(f"no {step!r} in {type(cur).__name__}") from None
    return cur


def as_seconds(value: Any, scale: float = 1.0) -> float:
    """A time value as float seconds: a number (times ``scale``) or a ROS/protobuf time struct."""
    if isinstance(value, Mapping):
        for s, ns in (("sec", "nanosec"), ("sec", "nsec"), ("secs", "nsecs"), ("seconds", "nanos")):
            if s in value:
                return float(value[s]) + 1e-9 * float(value.get(ns, 0))
        raise ValueError(f"time value {dict(value)!r} has no sec/nanosec fields")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"time value {value!r} is not a number")
    return float(value) * scale


@dataclass(frozen=True)
class SignalMap:
    """One telemetry column fed by one field of one topic."""

    topic: str
    field: FieldPath
    field_text: str
    column: str
    scale: float = 1.0
    offset: float = 0.0
    time: str = "log_time"  # log_time | publish_time | field path text
    time_scale: float = 1.0

    @property
    def time_path(self) -> FieldPath | None:
        return None if self.time in TIME_SOURCES else parse_field_path(self.time)


@dataclass(frozen=True)
class SignalMapping:
    """A parsed mapping file."""

    path: str
    signals: tuple[SignalMap, ...]

    @property
    def topics(self) -> set[str]:
        return {s.topic for s in self.signals}

    def for_topic(self, topic: str) -> list[SignalMap]:
        return [s for s in self.signals if s.topic == topic]


def load_mapping(spec: str | Path | Mapping[str, Any] | SignalMapping) -> SignalMapping:
    """Load and validate a mapping from a TOML path (or an already-parsed dict)."""
    if isinstance(spec, SignalMapping):
        return spec
    if isinstance(spec, Mapping):
        return _parse(dict(spec), "<mapping>")
    path = Path(spec)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"{path}: cannot read mapping file: {e.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    return _parse(doc, str(path))


def _parse(doc: dict[str, Any], where: str) -> SignalMapping:
    from jerboa_lab.model.telemetry import COLUMN_BY_NAME

    unknown_top = set(doc) - {"defaults", "signal"}
    if unknown_top:
        raise ConfigError(
            f"{where}: unknown table(s) {sorted(unknown_top)}: expected [defaults] and [[signal]]"
        )
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ConfigError(f"{where}: [defaults] must be a table")
    d_time = _time(defaults.get("time", "log_time"), where, "defaults.time")
    d_scale = _positive(defaults.get("time_scale", 1.0), where, "defaults.time_scale")
    entries = doc.get("signal")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(
            f"{where}: no [[signal]] entries: each maps a topic field to a telemetry column"
        )
    allowed = {"topic", "field", "column", "scale", "offset", "time", "time_scale"}
    out: list[SignalMap] = []
    seen: dict[str, int] = {}
    for i, e in enumerate(entries, 1):
        key = f"signal[{i}]"
        if not isinstance(e, dict):
            raise ConfigError(f"{where}: {key} must be a table")
        extra = set(e) - allowed
        if extra:
            raise ConfigError(
                f"{where}: {key}: unknown key(s) {sorted(extra)} (allowed: {sorted(allowed)})"
            )
        for req in ("topic", "field", "column"):
            if not isinstance(e.get(req), str) or not e[req].strip():
                raise ConfigError(f"{where}: {key}.{req}: required text is missing")
        col = e["column"].strip()
        if col not in COLUMN_BY_NAME or col == "t_s" or col.startswith("valid"):
            raise ConfigError(
                f"{where}: {key}.column: {col!r} is not a mappable telemetry column (see docs/telemetry.md)"
            )
        if col in seen:
            raise ConfigError(
                f"{where}: {key}.column: {col!r} is already fed by signal[{seen[col]}]"
            )
        seen[col] = i
        try:
            fpath = parse_field_path(e["field"])
        except ValueError as err:
            raise ConfigError(f"{where}: {key}.field: {err}") from None
        out.append(
            SignalMap(
                topic=e["topic"].strip(),
                field=fpath,
                field_text=e["field"].strip(),
                column=col,
                scale=_num(e.get("scale", 1.0), where, f"{key}.scale"),
                offset=_num(e.get("offset", 0.0), where, f"{key}.offset"),
                time=_time(e.get("time", d_time), where, f"{key}.time"),
                time_scale=_positive(e.get("time_scale", d_scale), where, f"{key}.time_scale"),
            )
        )
    return SignalMapping(where, tuple(out))


def _num(v: Any, where: str, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where}: {key}: must be a finite number, got {v!r}")
    return float(v)


def _positive(v: Any, where: str, key: str) -> float:
    """A time scale: seconds per unit of the time field, so it must be > 0."""
    x = _num(v, where, key)
    if x <= 0:
        raise ConfigError(
            f"{where}: {key}: must be > 0 (seconds per unit of the time field), got {x:g}"
        )
    return x


def _time(v: Any, where: str, key: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(f"{where}: {key}: must be 'log_time', 'publish_time' or a field path")
    v = v.strip()
    if v not in TIME_SOURCES:
        try:
            parse_field_path(v)
        except ValueError as err:
            raise ConfigError(f"{where}: {key}: {err}") from None
    return v


def describe(mapping: SignalMapping) -> Sequence[str]:
    """One line per signal, for ``jerboa-lab info``."""
    return [
        f"{s.topic}:{s.field_text} -> {s.column} (x{s.scale:g} {s.offset:+g}, time {s.time})"
        for s in mapping.signals
    ]
