"""Property-based: the vectorised decoder equals cantools on arbitrary payloads of every message."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jerboa_lab.model.profile import load_profile

PROFILE = load_profile()
NAMES = sorted(PROFILE.codec.messages)


@settings(max_examples=300, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=16),
)
def test_decode_matches_cantools(name, payloads):
    lay = PROFILE.codec.messages[name]
    msg = PROFILE.db.get_message_by_name(name)
    data = np.frombuffer(b"".join(payloads), np.uint8).reshape(-1, 8).copy()
    data[:, lay.length :] = 0
    ours = PROFILE.codec.decode(name, data)
    for i in range(len(data)):
        ref = msg.decode(bytes(data[i, : lay.length]), decode_choices=False)
        for sig, v in ref.items():
            if np.isnan(v):
                assert np.isnan(ours[sig][i])
            else:
                assert ours[sig][i] == pytest.approx(v, rel=1e-12, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(NAMES), data=st.data())
def test_encode_decode_round_trip_of_raw_counts(name, data):
    lay = PROFILE.codec.messages[name]
    raw = {}
    for s in lay.signals.values():
        if s.is_float:
            raw[s.name] = data.draw(st.floats(width=32, allow_nan=False))
        else:
            raw[s.name] = data.draw(st.integers(s.raw_min, s.raw_max))
    payload = PROFILE.codec.encode_raw(name, 1, **raw)
    back = PROFILE.codec.decode_raw(name, payload)
    for k, v in raw.items():
        assert back[k][0] == v
    enc = PROFILE.db.get_message_by_name(name).encode(raw, scaling=False, strict=False)
    assert bytes(payload[0, : lay.length]) == enc
