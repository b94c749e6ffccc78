"""Decoding and checking payloads: size, UTF-8, JSON numbers, depth, then the schema of their kind.

A compiled predicate per schema accepts the valid messages quickly; only a message it rejects goes
through jsonschema, to name the field and what is wrong.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from typing import Any

from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError, best_match

from mtrr_kg.errors import MessageError
from mtrr_kg.protocol.limits import MAX_DEPTH, MAX_MESSAGE_BYTES
from mtrr_kg.protocol.schemas import _TIME_PATTERN, SCHEMAS

_VALIDATORS = {name: Draft202012Validator(schema) for name, schema in SCHEMAS.items()}
for _schema in SCHEMAS.values():
    Draft202012Validator.check_schema(_schema)


# jsonschema takes ~100 µs per state vector, too slow for the intake path. Each schema is therefore
# also compiled into a plain predicate (for the keywords SCHEMAS uses); only a message it rejects goes
# through jsonschema, to explain the error. tests/test_protocol.py checks that both always agree.
Check = Callable[[Any], bool]

_PY_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "integer": (int,),
    "number": (int, float),
}
_KEYWORDS = {
    "$schema", "title", "type", "enum", "const", "minimum", "maximum", "minLength", "maxLength",
    "pattern", "maxItems", "items", "required", "properties", "allOf",
}  # fmt: skip


def _compile(schema: Mapping[str, Any]) -> Check:
    """A predicate equivalent to ``schema`` (JSON Schema 2020-12, the keywords in _KEYWORDS): the type
    and enum keywords, then the rule of the value's own JSON type, then the ``allOf`` branches."""
    unknown = set(schema) - _KEYWORDS
    if unknown:
        raise AssertionError(f"protocol schema keyword(s) {sorted(unknown)} are not compiled")
    declared = schema.get("type")
    names: list[str] = [declared] if isinstance(declared, str) else list(declared or [])
    types = frozenset(t for n in names for t in _PY_TYPES[n]) if names else None
    integral_floats = "integer" in names and "number" not in names  # 1.0 is an integer
    enum: tuple[Any, ...] | None = None
    if "enum" in schema or "const" in schema:
        enum = tuple(schema["enum"]) if "enum" in schema else (schema["const"],)
    by_type = _rules_by_type(schema)  # bool is not a number here: JSON true is not 1
    branches = tuple((_compile(b["if"]), _compile(b["then"])) for b in schema.get("allOf", ()))

    def check(v: Any) -> bool:
        t = type(v)
        if types is not None and t not in types and not (integral_floats and t is float and v.is_integer()):
            return False
        if enum is not None and not any(type(e) is t and e == v for e in enum):
            return False
        rule = by_type.get(t)
        if rule is not None and not rule(v):
            return False
        return not branches or all(then(v) for cond, then in branches if cond(v))

    return check


def _rules_by_type(schema: Mapping[str, Any]) -> dict[type, Check]:
    """The keywords that constrain one JSON type, as one predicate per Python type they apply to."""
    rules: dict[type, Check] = {}
    lo, hi = schema.get("minimum"), schema.get("maximum")
    if lo is not None or hi is not None:
        rules[int] = rules[float] = lambda v: not ((lo is not None and v < lo) or (hi is not None and v > hi))
    n_min, n_max = schema.get("minLength"), schema.get("maxLength")
    rx = re.compile(schema["pattern"]) if "pattern" in schema else None
    if n_min is not None or n_max is not None or rx is not None:

        def string(v: str) -> bool:
            if (n_min is not None and len(v) < n_min) or (n_max is not None and len(v) > n_max):
                return False
            return rx is None or rx.search(v) is not None

        rules[str] = string
    items_max = schema.get("maxItems")
    item = _compile(schema["items"]) if "items" in schema else None
    if items_max is not None or item is not None:
        rules[list] = lambda v: (
            (items_max is None or len(v) <= items_max) and (item is None or all(item(x) for x in v))
        )
    required = tuple(schema.get("required", ()))
    props = tuple((k, _compile(sub)) for k, sub in schema.get("properties", {}).items())
    if required or props:
        rules[dict] = lambda v: all(k in v for k in required) and all(c(v[k]) for k, c in props if k in v)
    return rules


_FAST: dict[str, Check] = {name: _compile(schema) for name, schema in SCHEMAS.items()}


def conforms(kind: str, obj: Any) -> bool:
    """Whether ``obj`` conforms to ``SCHEMAS[kind]`` (the fast predicate)."""
    return _FAST[kind](obj)


# --- Decoding and checking ------------------------------------------------------------------------


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


def _depth(value: Any) -> int:
    """Nesting depth of a decoded JSON value (iterative: never recursion-limited)."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 1)]
    while stack:
        item, d = stack.pop()
        if isinstance(item, dict):
            deepest = max(deepest, d)
            stack.extend((v, d + 1) for v in item.values())
        elif isinstance(item, list):
            deepest = max(deepest, d)
            stack.extend((v, d + 1) for v in item)
    return deepest


def decode(topic: str, payload: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> dict[str, Any]:
    """Decode a payload into a JSON object, applying the size, encoding, number and depth rules."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError(f"{topic}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > max_bytes:
        raise MessageError(f"{topic}: message of {len(payload)} bytes exceeds the limit of {max_bytes}")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MessageError(f"{topic}: payload is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        raise MessageError(
            f"{topic}: invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    except ValueError as exc:  # NaN / Infinity, or an integer too long to convert
        raise MessageError(f"{topic}: invalid JSON: {exc}") from None
    except RecursionError:
        raise MessageError(f"{topic}: nesting deeper than {MAX_DEPTH} levels") from None
    if not isinstance(value, dict):
        raise MessageError(f"{topic}: payload must be a JSON object, got {_json_type(value)}")
    nested = any(type(v) is dict or type(v) is list for v in value.values())
    if nested and _depth(value) > MAX_DEPTH:
        raise MessageError(f"{topic}: nesting deeper than {MAX_DEPTH} levels")
    if "\\u" in text:
        # A \uD800-style escape decodes to a lone surrogate: valid JSON, but not Unicode text that any
        # store can hold (it failed deep in the history driver). Only escapes can produce one.
        try:
            json.dumps(value, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError:
            raise MessageError(
                f"{topic}: a string holds a lone surrogate escape (not valid Unicode)"
            ) from None
    return value


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    return "object"


def _short(value: Any) -> str:
    text = json.dumps(value, ensure_ascii=False) if not isinstance(value, dict | list) else _json_type(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _explain(error: ValidationError) -> tuple[str, str]:
    """(field path, what is wrong) for a schema error, without echoing large values."""
    path = "/".join(str(p) for p in error.absolute_path)
    kind = error.validator
    expected: Any = error.validator_value
    instance: Any = error.instance
    if kind == "required":
        missing = next((k for k in expected if k not in instance), "?")
        return (f"{path}/{missing}" if path else str(missing)), "missing"
    if kind == "type":
        wanted = " or ".join(expected) if isinstance(expected, list) else expected
        return path, f"expected {wanted}, got {_json_type(instance)}"
    if kind in ("enum", "const"):
        allowed = expected if kind == "enum" else [expected]
        return path, f"{_short(instance)} is not one of {', '.join(map(str, allowed))}"
    if kind == "maxLength":
        return path, f"longer than {expected} characters ({len(instance)})"
    if kind == "minLength":
        return path, "must not be empty" if expected == 1 else f"shorter than {expected} characters"
    if kind in ("minimum", "maximum"):
        side = "below the minimum" if kind == "minimum" else "above the maximum"
        return path, f"{_short(instance)} is {side} of {expected}"
    if kind == "maxItems":
        return path, f"more than {expected} items"
    if kind == "pattern":
        if expected == _TIME_PATTERN:
            return path, f"{_short(instance)} is not an RFC 3339 time with a timezone"
        return path, f"{_short(instance)} does not match {expected}"
    return path, error.message[:200]


def _validate(kind: str, topic: str, obj: Mapping[str, Any]) -> None:
    if _FAST[kind](obj):
        return
    error = best_match(_VALIDATORS[kind].iter_errors(obj))
    if error is not None:
        where, what = _explain(error)
        raise MessageError(f"{topic}: field {where!r}: {what}" if where else f"{topic}: {what}")


def _time_of(topic: str, name: str, text: str) -> datetime:
    try:
        value = datetime.fromisoformat(text.replace("z", "Z"))
    except ValueError:
        raise MessageError(f"{topic}: field {name!r}: {_short(text)} is not a valid RFC 3339 time") from None
    if value.tzinfo is None:  # the pattern requires an offset; kept as a guard
        raise MessageError(f"{topic}: field {name!r}: time {text!r} has no timezone")
    try:
        return value.astimezone(UTC)
    except OverflowError:
        raise MessageError(f"{topic}: field {name!r}: {_short(text)} is out of range in UTC") from None
