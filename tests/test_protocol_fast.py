"""The state vector's fast path (mtrr_kg/protocol/fast.py) agrees with the checked path: whatever it
accepts, the slow path accepts as the same record; whatever the slow path refuses, it declines (so the
refusal keeps its explanation)."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mtrr_kg import protocol
from mtrr_kg.errors import MessageError
from mtrr_kg.protocol import fast
from mtrr_kg.protocol.messages import _vehicle_report
from mtrr_kg.testing import state_vector

TOPIC = protocol.state_topic("NTNU")
BASE: dict[str, Any] = state_vector(
    "NTNU",
    time="2026-05-04T10:30:15.5Z",
    msg_id="NTNU-2",
    depth=12.0,
    altitude=100.0,
    battery=80.0,
    salinity=31.5,
    temperature=8.0,
)
FIELDS = sorted(protocol.SCHEMAS["state"]["properties"])
values = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**20), max_value=10**20)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.floats(min_value=-200, max_value=400)
    | st.text(max_size=12)
    | st.sampled_from(
        ["2026-02-30T00:00:00Z", "2026-05-04T10:30:15+02:00", "2026-05-04 10:30:15z", "", "x" * 300]
    )
    | st.lists(st.integers(), max_size=2)
)


def _slow(payload: bytes) -> Any:
    """What today's checked path makes of ``payload``: a StateVector, or the MessageError text."""
    try:
        codename, obj = _vehicle_report(TOPIC, payload, "state", "state")
    except MessageError as exc:
        return str(exc)
    return codename, obj


def _agree(payload: bytes) -> None:
    try:
        quick = fast.state_vector(TOPIC, "NTNU", payload)
    except MessageError as exc:  # only the time check raises, with the slow path's own words
        with pytest.raises(MessageError) as slow_exc:
            protocol.parse_state_vector(TOPIC, payload)
        assert str(slow_exc.value) == str(exc)
        return
    slow = _slow(payload)
    if quick is None:
        return  # declined: parse_state_vector takes the slow path
    assert not isinstance(slow, str), f"fast path accepted what the checked path refuses: {slow}"
    assert quick == protocol.parse_state_vector(TOPIC, payload)
    _, obj = slow
    assert quick.lat == float(obj["lat"]) and quick.msg_id == obj["msg_id"]
    assert quick.battery == (None if "battery" not in obj else float(obj["battery"]))


def test_a_plain_vector_takes_the_fast_path() -> None:
    vector = fast.state_vector(TOPIC, "NTNU", json.dumps(BASE).encode())
    assert vector is not None and vector == protocol.parse_state_vector(TOPIC, json.dumps(BASE).encode())
    assert vector.battery == 80.0 and vector.time.utcoffset() is not None


@pytest.mark.parametrize(
    "payload",
    [
        json.dumps({**BASE, "battery": None}).encode(),  # optional, but never null
        json.dumps({**BASE, "lat": True}).encode(),
        json.dumps({**BASE, "vehicle": "OTHER"}).encode(),
        json.dumps({**BASE, "extra": {"nested": [1]}}).encode(),
        json.dumps({**BASE, "msg_id": "é"}, ensure_ascii=False).encode(),
        json.dumps({**BASE, "msg_id": "\ud800"}).encode(),  # a lone surrogate escape
        json.dumps({**BASE, "extra": 0}).encode().replace(b'"extra": 0', b'"extra": ' + b"9" * 5000),
        json.dumps(BASE).encode().replace(b"63.44", b"NaN"),
    ],
)
def test_what_the_fast_path_cannot_vouch_for_is_declined(payload: bytes) -> None:
    assert fast.state_vector(TOPIC, "NTNU", payload) is None


def test_refusals_keep_their_explanation() -> None:
    with pytest.raises(MessageError, match=r"state: field 'lat': 95 is above the maximum of 90"):
        protocol.parse_state_vector(TOPIC, json.dumps({**BASE, "lat": 95}).encode())
    with pytest.raises(MessageError, match=r"field 'battery': expected number, got null"):
        protocol.parse_state_vector(TOPIC, json.dumps({**BASE, "battery": None}).encode())


@settings(max_examples=1500, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([*FIELDS, "extra"]), values), max_size=3), st.booleans())
def test_fast_and_checked_paths_agree(changes: list[tuple[str, Any]], drop: bool) -> None:
    obj = dict(BASE)
    for name, value in changes:
        if drop and name in obj:
            del obj[name]
        else:
            obj[name] = value
    _agree(json.dumps(obj).encode())


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=120))
def test_fast_path_on_arbitrary_bytes(tail: bytes) -> None:
    _agree(json.dumps(BASE).encode()[:-1] + tail)
