"""The state vector's fast path: decoded and checked in one C call (msgspec), for the high-rate stream.

:func:`state_vector` returns the record, or None when it cannot vouch for the message: the caller then
takes today's path (:mod:`~mtrr_kg.protocol.checks`), which accepts or refuses it with its usual
explanation. So the fast path only ever *accepts*, and only what the slow path accepts in the same way
(tests/test_protocol_fast.py checks the two agree on generated messages). It is taken only for payloads
where the two decoders cannot differ: at most :data:`FAST_MAX_BYTES` (Python's ``json`` refuses
integers of more than 4,300 digits, msgspec skips them in unknown fields), ASCII without escapes (no
invalid UTF-8, no lone surrogate), and one flat object (no nesting to count). The msgspec type is built
from ``SCHEMAS["state"]``, so its bounds are the schema's.

Measured on this machine (benchmarks/results/broker.md): the slow path about 11 µs per state vector,
this one about 4 µs.
"""

from __future__ import annotations

from typing import Annotated, Any

import msgspec

from mtrr_kg.model import StateVector
from mtrr_kg.protocol.checks import _time_of
from mtrr_kg.protocol.schemas import SCHEMAS

#: Largest payload the fast path takes (a state vector is about 250 bytes).
FAST_MAX_BYTES = 4096


def _field(schema: dict[str, Any]) -> Any:
    """The msgspec type of one property of SCHEMAS["state"] (numbers and strings only)."""
    if schema["type"] == "number":
        return Annotated[float, msgspec.Meta(ge=schema["minimum"], le=schema["maximum"])]
    if schema["type"] == "string":
        meta = {"min_length": schema.get("minLength"), "max_length": schema.get("maxLength")}
        if "pattern" in schema:
            meta["pattern"] = schema["pattern"]
        return Annotated[str, msgspec.Meta(**{k: v for k, v in meta.items() if v is not None})]
    raise AssertionError(f"state schema type {schema['type']!r} has no fast-path type")


def _state_struct() -> type[msgspec.Struct]:
    schema = SCHEMAS["state"]
    required = schema["required"]
    props = schema["properties"]
    fields: list[Any] = [(name, _field(props[name])) for name in required]
    # Optional fields may be absent but never null (the schema says number): UNSET is not decodable.
    optional = [name for name in props if name not in required]
    fields += [(name, _field(props[name]) | msgspec.UnsetType, msgspec.UNSET) for name in optional]
    return msgspec.defstruct("StateMessage", fields)


_STATE = _state_struct()
_DECODER = msgspec.json.Decoder(_STATE)


def _opt(value: Any) -> float | None:
    return None if value is msgspec.UNSET else float(value)


def state_vector(topic: str, codename: str, payload: Any) -> StateVector | None:
    """The state vector of ``payload`` from ``codename``'s state topic, or None: take the slow path."""
    if type(payload) is not bytes or len(payload) > FAST_MAX_BYTES or not payload.isascii():
        return None
    if b"\\" in payload or b"[" in payload or payload.count(b"{") != 1:
        return None
    try:
        m: Any = _DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    if m.vehicle != codename:
        return None
    return StateVector(
        vehicle=codename,
        time=_time_of(topic, "time", m.time),
        lat=m.lat,
        lon=m.lon,
        depth=m.depth,
        altitude=m.altitude,
        speed=m.speed,
        heading=m.heading,
        msg_id=m.msg_id,
        battery=_opt(m.battery),
        salinity=_opt(m.salinity),
        temperature=_opt(m.temperature),
    )
