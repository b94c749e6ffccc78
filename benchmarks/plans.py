"""Synthetic plans for the benchmarks: a given number of high- and low-level actions over given vehicles.

Which actions are dispatched follows from the fleet (``examples/fleet.ttl``): NTNU and MAROB plan
onboard and receive high-level actions; PORTO1 and PORTO2 do not, and receive the low-level
decomposition. The shape chosen (:func:`allocate`):

- with low-level actions and a legacy vehicle (PORTO1/PORTO2) in the mission, each legacy vehicle takes
  up to 3 high-level actions (TRANSIT, SURVEY, TRANSIT) and the low-level actions are shared among the
  legacy vehicles under them (each of its high-level actions keeps at least one child); the other
  high-level actions go to the planners. Dispatched: the planners' high-level + every low-level action.
- otherwise (no low-level actions, or only planners in the mission) every high-level action goes to the
  planners (round robin), the legacy vehicles stay assigned with nothing to do, and the low-level
  actions (if any) decompose the planners' actions and are never dispatched. Dispatched: the high level.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rdflib import BNode, Graph, Literal, Namespace, URIRef
from rdflib.namespace import RDF, XSD

from mtrr_kg import vocab as V

FLEET = Namespace("https://example.org/trondheim/fleet/")
PLANNERS = ("NTNU", "MAROB")  # the vehicles of examples/fleet.ttl with mtrr:OnboardPlanning
AREA = "POLYGON((10.33 63.43, 10.40 63.43, 10.40 63.46, 10.33 63.46, 10.33 63.43))"


@dataclass
class Allocation:
    """Per vehicle: its high-level actions, and the low-level children under each of them."""

    high: dict[str, int] = field(default_factory=dict)
    low: dict[str, list[int]] = field(default_factory=dict)  # codename → children per high action

    def dispatched(self) -> dict[str, int]:
        """Tasks each vehicle receives over the whole plan."""
        return {v: (n if v in PLANNERS else sum(self.low[v])) for v, n in self.high.items()}


def _share(total: int, parts: int) -> list[int]:
    return [total // parts + (1 if i < total % parts else 0) for i in range(parts)]


def allocate(high: int, low: int, vehicles: list[str]) -> Allocation:
    """How ``high`` and ``low`` actions are laid out over ``vehicles`` (see the module docstring)."""
    planners = [v for v in vehicles if v in PLANNERS]
    legacy = [v for v in vehicles if v not in PLANNERS]
    out = Allocation({v: 0 for v in vehicles}, {v: [] for v in vehicles})
    if not planners:
        raise ValueError(f"no onboard planner among {vehicles}: this shape needs one")
    if low and legacy and high > len(legacy):
        per = max(1, min(3, (high - 1) // len(legacy), *_share(low, len(legacy))))
        for v, n_low in zip(legacy, _share(low, len(legacy)), strict=True):
            out.high[v] = per
            out.low[v] = _share(n_low, per)
        rest = high - per * len(legacy)
        for v, n in zip(planners, _share(rest, len(planners)), strict=True):
            out.high[v] = n
        return out
    for v, n in zip(planners, _share(high, len(planners)), strict=True):
        out.high[v] = n
    if low:  # decompositions of the planners' actions: stored, never dispatched
        v0 = planners[0]
        out.low[v0] = _share(low, out.high[v0])
    return out


def build_plan(mission_id: str, high: int, low: int, vehicles: list[str]) -> tuple[Graph, Allocation]:
    """A conforming plan with exactly ``high`` high-level and ``low`` low-level actions."""
    alloc = allocate(high, low, vehicles)
    m = Namespace(f"https://example.org/bench/{mission_id}/")
    g = Graph()
    mission, plan = m["mission"], m["plan"]
    g.add((mission, RDF.type, V.Mission))
    g.add((mission, V.missionId, Literal(mission_id)))
    g.add((mission, V.hasPlan, plan))
    _geometry(g, mission, V.referencePoint, "POINT(10.3524 63.4417)")
    _geometry(g, mission, V.operatingArea, AREA)
    g.add((plan, RDF.type, V.MissionPlan))
    for code in vehicles:
        g.add((mission, V.assignedVehicle, FLEET[code]))

    def action(name: str, level: URIRef, code: str, seq: int) -> URIRef:
        a = m[name]
        g.add((plan, V.hasAction, a))
        g.add((a, RDF.type, level))
        task = V.GOTO_WAYPOINT if level == V.LowLevelAction else V.TRANSIT
        g.add((a, V.taskType, task))
        g.add((a, V.assignedTo, FLEET[code]))
        g.add((a, V.sequence, Literal(seq)))
        lon = 10.34 + 0.01 * (sum(map(ord, code)) % 5)
        _geometry(g, a, V.target, f"POINT({lon:.4f} {63.435 + (seq % 40) * 0.0005:.4f})")
        g.add((a, V.speed, Literal("1.5", datatype=XSD.decimal)))
        if code != "MAROB":
            g.add((a, V.depth, Literal("8.0", datatype=XSD.decimal)))
        return a

    for code in vehicles:
        seq = 0
        for h in range(alloc.high[code]):
            parent = action(f"{code}-h{h + 1}", V.HighLevelAction, code, h + 1)
            kids = alloc.low[code][h] if h < len(alloc.low[code]) else 0
            for _ in range(kids):
                seq += 1
                child = action(f"{code}-l{seq}", V.LowLevelAction, code, seq)
                g.add((child, V.parentAction, parent))
    return g, alloc


def _geometry(g: Graph, subject: URIRef, prop: URIRef, wkt: str) -> None:
    node = BNode()
    g.add((subject, prop, node))
    g.add((node, RDF.type, V.GEO.Geometry))
    g.add((node, V.GEO.asWKT, Literal(wkt, datatype=V.GEO.wktLiteral)))
