"""Frames from decoded message dicts (JSON, protobuf, FdFrame): field aliases, times, payloads."""

from __future__ import annotations

import base64
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from jerboa_lab.ingest.mapping import as_seconds
from jerboa_lab.ingest.mcap.scan import MessageBlock
from jerboa_lab.model.frames import FrameBatch, FrameFlags

T_KEYS = ("timestamp", "t", "time", "stamp", "t_unix_s")
ID_KEYS = ("id", "arbitration_id", "can_id", "arb_id")
EXT_KEYS = ("is_extended", "is_extended_id", "extended")
ERR_KEYS = ("is_error", "is_error_frame", "error")
RTR_KEYS = ("is_rtr", "is_remote", "is_remote_frame", "remote")


def first_of(d: dict[str, Any], keys: tuple[str, ...], default: Any = None) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return default


def _payload(v: Any) -> bytes:
    if isinstance(v, bytes | bytearray):
        return bytes(v)
    if isinstance(v, list):
        return bytes(v)
    if isinstance(v, str):
        s = v.replace(" ", "")
        try:
            return bytes.fromhex(s)
        except ValueError:
            return base64.b64decode(v, validate=True)
    raise ValueError(f"data must be a list of bytes, hex or base64 text, not {type(v).__name__}")


def _unix_seconds(v: float) -> float:
    """A numeric frame time as Unix seconds: values beyond 1e11 are taken as ms, us or ns."""
    a = abs(v)
    if a < 1e11:
        return v
    return v * (1e-3 if a < 1e14 else 1e-6 if a < 1e17 else 1e-9)


def dicts_to_frames(objs: list[dict[str, Any]], log_t: np.ndarray) -> FrameBatch:
    """Frame dicts (JSON or protobuf) to a FrameBatch; raises ValueError on a bad entry."""
    n = len(objs)
    t = np.empty(n, np.float64)
    ids = np.empty(n, np.uint32)
    dlc = np.empty(n, np.uint8)
    fl = np.zeros(n, np.uint8)
    data = np.zeros((n, 8), np.uint8)
    for i, o in enumerate(objs):
        ts = first_of(o, T_KEYS)
        sec = _unix_seconds(as_seconds(ts)) if ts is not None and ts != {} else 0.0
        t[i] = sec if sec != 0.0 else log_t[i]  # absent or zero time: the MCAP log time
        ids[i] = int(first_of(o, ID_KEYS))
        p = _payload(o["data"])[:8]
        data[i, : len(p)] = np.frombuffer(p, np.uint8)
        dlc[i] = int(o.get("dlc", len(p)) or len(p))
        fl[i] = (
            (FrameFlags.EXTENDED if first_of(o, EXT_KEYS, False) else 0)
            | (FrameFlags.ERROR if first_of(o, ERR_KEYS, False) else 0)
            | (FrameFlags.REMOTE if first_of(o, RTR_KEYS, False) else 0)
        )
    return FrameBatch(t, ids, dlc, data, fl)


def frames_from_dicts(
    objs: list[Any], blk: MessageBlock, topic: str, problems: list[str]
) -> tuple[FrameBatch, np.ndarray]:
    """Frames from one block's decoded messages (None where one did not decode); and the rows kept."""
    good = np.array([i for i, o in enumerate(objs) if isinstance(o, dict)], np.int64)
    if len(good) < len(objs):
        problems.append(
            f"{blk.where}: {len(objs) - len(good)} undecodable frame message(s) on {topic!r}: skipped"
        )
    log_t = blk.log_time.astype(np.float64) * 1e-9
    try:
        return dicts_to_frames([objs[i] for i in good.tolist()], log_t[good]), good
    except (ValueError, TypeError, KeyError) as e:
        problems.append(f"{blk.where}: bad frame message on {topic!r} ({e}): block skipped")
        return FrameBatch.empty(), np.empty(0, np.int64)


def per_message(decode: Callable[[bytes], Any]) -> Callable[[MessageBlock], list[Any]]:
    """A block decoder from a one-message decoder: None where a message does not decode."""

    def run(blk: MessageBlock) -> list[Any]:
        out: list[Any] = []
        for p in blk.payloads():
            try:
                out.append(decode(p))
            except (ValueError, KeyError, struct.error, UnicodeDecodeError):
                out.append(None)
        return out

    return run
