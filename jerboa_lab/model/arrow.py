"""Arrow tables with real missing values and units: what Parquet exports are built from.

Inside Jerboa Lab a missing value is NaN (floats) or -1 (the integer "unknown" of
:func:`jerboa_lab.model.telemetry.empty_column`, and ``trial_index`` outside any trial), because
numpy arrays have no null. In a Parquet file that a lab opens with pandas, DuckDB or Polars a
missing value must be NULL, or ``IS NULL`` and pandas' nullable dtypes do not see the gaps. So:

- float NaN -> NULL; ``-1`` in the integer columns whose contract says "-1 unknown" -> NULL;
- each field carries its unit in its Arrow metadata (``b"unit"``, e.g. ``b"m/s"``; the column
  name keeps its unit suffix as everywhere in the app) and, for telemetry, its meaning (``b"doc"``);
- the schema carries pandas metadata naming the nullable dtypes (``Float64``, ``Int8``,
  ``boolean`` ...), so a plain ``pandas.read_parquet`` gives ``<NA>`` and not NaN.

CSV is unchanged (an empty field is missing there, docs/cli.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

STRIDE_UNITS: dict[str, str] = {
    **dict.fromkeys(
        ("t_td", "t_lo", "t_next_td", "stance_s", "flight_s", "apex_t", "t_td_robot",
         "t_lo_robot", "td_robot_dt", "lo_robot_dt"),
        "s",
    ),
    **dict.fromkeys(
        ("beta_td", "beta_lo", "gamma", "beta_neutral", "beta_neutral_pred", "beta_cmd"), "rad"
    ),
    **dict.fromkeys(
        ("xdot_td", "zdot_td", "w_tan", "w_rad", "w_rad_lo", "w_tan_lo", "xdot_lo", "zdot_lo",
         "speed_mean"),
        "m/s",
    ),
    **dict.fromkeys(("a1_td", "a2_td", "a1_lo", "a2_lo"), "kg*m^2*rad"),
    **dict.fromkeys(("apex_z", "stride_length", "chi_lo", "flight_rms"), "m"),
    "peak_tau_tail": "N*m",
}  # fmt: skip
"""Units of the stride table's columns (docs/strides.md); the gains' come from the profile."""

STRIDE_UNKNOWN_INT: frozenset[str] = frozenset({"trial_index"})
"""Stride columns where -1 means 'none' (outside any trial)."""


def _pandas_dtype(t: Any) -> str:
    import pyarrow as pa

    if pa.types.is_floating(t):
        return "Float64" if t.bit_width == 64 else "Float32"
    if pa.types.is_integer(t):
        return f"{'U' if pa.types.is_unsigned_integer(t) else ''}Int{t.bit_width}"
    if pa.types.is_boolean(t):
        return "boolean"
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return "string"
    return ""


def with_nullable_pandas(table: Any) -> Any:
    """``table`` with pandas metadata that restores nullable dtypes (no index column)."""
    import pandas as pd
    import pyarrow as pa

    empty = {}
    for f in table.schema:
        dt = _pandas_dtype(f.type)
        empty[f.name] = pd.array([], dtype=dt) if dt else pd.Series([], dtype=object)
    pmeta = pa.Table.from_pandas(pd.DataFrame(empty), preserve_index=False).schema.metadata
    md = dict(table.schema.metadata or {})
    md[b"pandas"] = pmeta[b"pandas"]
    return table.replace_schema_metadata(md)


def nullable_array(values: np.ndarray, unknown_int: bool = False) -> Any:
    """One numpy column as an Arrow array: NaN (floats) or -1 (``unknown_int``) become NULL."""
    import pyarrow as pa

    a = np.asarray(values)
    if a.dtype.kind == "f":
        mask = np.isnan(a)
        return pa.array(a, mask=mask) if mask.any() else pa.array(a)
    if unknown_int and a.dtype.kind in "iu":
        mask = a == -1
        return pa.array(a, mask=mask) if mask.any() else pa.array(a)
    if a.dtype == object:
        return pa.array(a, from_pandas=True)
    return pa.array(a)


def _field_md(unit: str, doc: str = "") -> dict[bytes, bytes] | None:
    md = {}
    if unit:
        md[b"unit"] = unit.encode()
    if doc:
        md[b"doc"] = doc.encode()
    return md or None


def telemetry_arrow(tel: Any, metadata: Mapping[str, str] | None = None) -> Any:
    """The telemetry table as Arrow: nullable columns, unit and meaning per field."""
    import pyarrow as pa

    from jerboa_lab.model.telemetry import COLUMN_BY_NAME

    arrays, fields = [], []
    for name, values in tel.columns.items():
        c = COLUMN_BY_NAME.get(name)
        unknown = c is not None and "-1 unknown" in c.doc
        arr = nullable_array(values, unknown_int=unknown)
        arrays.append(arr)
        md = _field_md(c.unit, c.doc) if c is not None else None
        fields.append(pa.field(name, arr.type, nullable=True, metadata=md))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    table = with_nullable_pandas(table)
    if metadata:
        md = dict(table.schema.metadata or {})
        md.update({k.encode(): v.encode() for k, v in metadata.items()})
        table = table.replace_schema_metadata(md)
    return table


def stride_units(columns: Any, profile: Any = None) -> dict[str, str]:
    """Unit of each stride-table column that has one (gains: the profile's gain units)."""
    out = {c: STRIDE_UNITS[c] for c in columns if c in STRIDE_UNITS}
    if profile is None:
        from jerboa_lab.model.profile import load_profile

        profile = load_profile()
    for name, spec in getattr(profile, "gains", {}).items():
        col = f"gain_{name}"
        if col in columns and getattr(spec, "unit", ""):
            out[col] = spec.unit
    return out


def strides_arrow(df: Any, profile: Any = None) -> Any:
    """A stride table (pandas) as Arrow: NaN and ``trial_index`` -1 are NULL, units per field."""
    import pyarrow as pa

    units = stride_units(df.columns, profile)
    arrays, fields = [], []
    for name in df.columns:
        s = df[name]
        if isinstance(s.dtype, np.dtype) and s.dtype.kind in "fiub":
            arr = nullable_array(s.to_numpy(), unknown_int=name in STRIDE_UNKNOWN_INT)
        else:
            arr = pa.array(s, from_pandas=True)
        if pa.types.is_null(arr.type):  # an all-empty object column: keep it a string column
            arr = pa.nulls(len(s), pa.string())
        arrays.append(arr)
        fields.append(
            pa.field(str(name), arr.type, nullable=True, metadata=_field_md(units.get(name, "")))
        )
    return with_nullable_pandas(pa.Table.from_arrays(arrays, schema=pa.schema(fields)))
