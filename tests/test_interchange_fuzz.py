"""Fuzzing the importers: any change to a valid file gives a plan or an InputError, never another
exception (the CLI would print a traceback; the console would fail)."""

from __future__ import annotations

import json
import random
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mtrr_kg.errors import InputError
from mtrr_kg.interchange import import_plan
from tests.conftest import DATA

QGC = DATA / "interchange" / "qgc"
NEPTUS = DATA / "interchange" / "neptus"
SEEDS_QGC = ["survey.plan", "change-speed.plan", "geofence.plan", "return-to-launch.plan", "loiter-time.plan"]
SEEDS_NEPTUS = ["rows.nmis", "sequence.nmis", "sensors.nmis", "goto-offsets.nmis", "two-plans.nmis"]

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=8,
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def _ok_or_input_error(data: bytes, name: str, vehicles: Any) -> None:
    try:
        import_plan(data, name, vehicles=vehicles, skip_unsupported=random.random() < 0.5)
    except InputError as exc:
        assert str(exc)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(SEEDS_QGC), st.randoms(use_true_random=False), json_values, st.booleans())
def test_qgc_mutations_are_plans_or_input_errors(
    seed: str, rnd: random.Random, value: Any, delete: bool
) -> None:
    doc = json.loads((QGC / seed).read_text())
    path = rnd.choice(_paths(doc))
    if delete and path:
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        del parent[path[-1]]
    else:
        doc = _replace(doc, path, value)
    _ok_or_input_error(json.dumps(doc).encode(), "fuzz.plan", ["SUB"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(SEEDS_NEPTUS), st.randoms(use_true_random=False), st.text(max_size=12), st.integers(0, 3)
)
def test_neptus_mutations_are_plans_or_input_errors(
    seed: str, rnd: random.Random, text: str, mode: int
) -> None:
    data = (NEPTUS / seed).read_text()
    at = rnd.randrange(len(data))
    span = rnd.randrange(1, 40)
    if mode == 0:  # replace a span of characters
        data = data[:at] + text + data[at + span :]
    elif mode == 1:  # replace the text of one element
        start = data.find(">", at) + 1
        end = data.find("<", start)
        if 0 < start < end:
            data = data[:start] + text + data[end:]
    elif mode == 2:  # drop a span
        data = data[:at] + data[at + span :]
    else:  # duplicate a span
        data = data[:at] + data[at : at + span] * 2 + data[at + span :]
    _ok_or_input_error(data.encode("utf-8", "surrogatepass"), "fuzz.nmis", {"auv-1": "SUB", "auv-2": "OTHER"})


@given(st.binary(max_size=200))
def test_arbitrary_bytes_are_input_errors(data: bytes) -> None:
    for name in ("x.plan", "x.nmisz", "x.nmis", "x.bin"):
        _ok_or_input_error(data, name, ["SUB"] if name.endswith(".plan") else {"auv-1": "SUB"})
