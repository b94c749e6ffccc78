"""A restart: the fleet registry, availability and every active or paused mission come back from
history and the graph, and the missions continue where they stopped.

:func:`restore_mission` rebuilds one mission from its recorded plan text, the plan changes since
(applied to the plan in memory; the graph has them from the journal), its task states and
dispatch records; a current task with no dispatch record is sent now (the one window for a doubled
dispatch: docs/architecture.md).
"""

from __future__ import annotations

import logging
from urllib.parse import unquote

from rdflib import Graph, URIRef

from mtrr_kg import recovery, vocab
from mtrr_kg.adaptation import apply_to_graph, from_ntriples
from mtrr_kg.errors import StoreError
from mtrr_kg.fleet import PlanState, build_virtual_vehicles
from mtrr_kg.mission import ending, proposals
from mtrr_kg.mission.dispatch import dispatch
from mtrr_kg.mission.fleet import load_registry, store_fleet
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.start import skolemizer, split_coordinates
from mtrr_kg.mission.state import Book, MissionRuntime, Proposal
from mtrr_kg.model import MissionState, Vehicle
from mtrr_kg.plan import parse_fleet, parse_mission, read_rdf
from mtrr_kg.queries import load_query

log = logging.getLogger("mtrr_kg.manager")


def restore(book: Book, ports: Ports) -> list[str]:
    """Reload the registry, replay the graph past its watermark, remember availability, restore
    each recorded mission (one that fails is skipped and notified). Returns the restored ids."""
    load_registry(book, ports)
    try:  # what the graph lacks past its watermark (a crash), now that vehicles are known
        ports.writer.flush()
    except StoreError as exc:
        log.warning("graph replay deferred, the graph refused it: %s", exc)
    sweep_unstarted_missions(ports)
    # Availability survives the restart: a vehicle heard from just before it is available
    # now (until its freshness window passes), not "never seen" until it reports again.
    now = ports.clock()
    codenames = [v.codename for v in book.fleet.values()]
    for codename, last in ports.history.last_vector_times(codenames).items():
        book.registry.remember(codename, min(last, now), now)
    # One mission that cannot be restored is skipped and notified, never the manager's end.
    restored = recovery.restore_each(
        (book, ports),
        ports.history.missions([MissionState.ACTIVE, MissionState.PAUSED]),
        lambda rec: restore_mission(book, ports, rec.id, rec.plan_text, rec.mode, rec.state),
    )
    ports.writer.notify()
    return restored


_NAMED_GRAPHS = "SELECT DISTINCT ?g WHERE { GRAPH ?g { } }"
# Any node the writer or the manager stores for a started mission (a start stores none before the
# mission is recorded): a mission graph holding one is never a leftover of a start.
_HOLDS_REPORTS = f"""ASK {{
  VALUES ?c {{
    <{vocab.StateVector}> <{vocab.TaskStatusReport}> <{vocab.VehicleEventReport}> <{vocab.Dispatch}>
  }}
  GRAPH ?g {{ ?r a ?c }}
}}"""


def sweep_unstarted_missions(ports: Ports) -> list[str]:
    """Empty the mission graphs a start left behind when it stopped before recording its mission:
    a large plan goes into its graph by the store's bulk loader, which is not atomic, before the
    mission is recorded (:func:`~mtrr_kg.mission.start.load_plan`), so a crash in the middle leaves
    part of a plan for a mission no one started. Such a graph is one named as a mission's whose
    mission the history does not know and that holds no report, vector or dispatch. Run at restore,
    before any start (a start under way has not recorded its mission yet either). Returns the
    mission ids whose graphs were emptied; a store that refuses is logged, never raised."""
    prefix = str(vocab.mission_graph(""))
    try:
        graphs = [str(row["g"]) for row in ports.graph.select(_NAMED_GRAPHS)]
        candidates = {unquote(g[len(prefix) :]): g for g in graphs if g.startswith(prefix)}
        if not candidates:
            return []
        known = {rec.id for rec in ports.history.missions()}
        swept: list[str] = []
        for mission_id, graph in sorted(candidates.items()):
            mgraph = vocab.mission_graph(mission_id)
            if mission_id in known or str(mgraph) != graph:
                continue
            if ports.graph.ask(_HOLDS_REPORTS, {"g": mgraph}):
                continue
            ports.graph.clear(mgraph)
            swept.append(mission_id)
            log.warning("mission graph of %r emptied: a start that was never recorded left it", mission_id)
    except StoreError as exc:
        log.warning("mission graphs of unrecorded starts not swept: %s", exc)
        return []
    return swept


def restore_mission(
    book: Book, ports: Ports, mission_id: str, plan_text: str, mode: str, state: MissionState
) -> None:
    """Rebuild one recorded mission and continue it (raises whatever prevents it)."""
    # The history's own text, written by a start within its limits of the time: not capped now
    record = read_rdf(plan_text, name=f"history of mission {mission_id!r}", max_bytes=None, max_triples=None)
    mission = parse_mission(record)
    vehicles_all = parse_fleet(record)
    vehicles = {iri: vehicles_all[iri] for iri in mission.vehicles if iri in vehicles_all}
    plan = _plan_as_started(record, mission_id, URIRef(mission.iri), vehicles_all)
    # The plan as it runs: the plan changes, in order, applied to it in memory. The graph has them
    # from the journal (the writer replayed what it lacked before the missions are restored).
    changes = ports.history.plan_changes(mission_id)
    for rec in changes:
        apply_to_graph(plan, from_ntriples(rec.removed), from_ntriples(rec.added))
    _ensure_stored(ports, mission_id, plan)
    store_fleet(book, ports, record, vehicles)
    vvs = build_virtual_vehicles(ports.graph, mission_id, vehicles)
    states = ports.history.task_states(mission_id)
    sent = {d.task.task for d in ports.history.dispatches(mission_id)}
    for vv in vvs.values():
        vv.restore(states, sent)
    rt = MissionRuntime(mission, "full" if mode == "full" else "task", state, vvs, plan, len(changes))
    _propose_again(ports, rt)
    book.missions[mission_id] = rt
    book.route(rt)
    if state is MissionState.ACTIVE:
        dispatch(ports, rt, list(vvs.values()))
    ports.notify("mission_restored", mission_id, None, rt.summary()["vehicles"])
    proposals.adapt(book, ports, rt)
    ending.check_mission_end(book, ports, rt)


def _plan_as_started(
    record: Graph, mission_id: str, mission: URIRef, vehicles_all: dict[str, Vehicle]
) -> Graph:
    """The plan as started, with the node names it was stored under, from its history record."""
    skolem = skolemizer(mission_id)
    coords, rest = split_coordinates(record, mission)
    # Vehicle descriptions (of every vehicle recorded with the plan) are the fleet's, not the plan's.
    fleet_triples = {t for iri in vehicles_all for t in record.triples((URIRef(iri), None, None))}
    plan = Graph()
    for s, p, o in [*coords, *rest]:
        if (s, p, o) not in fleet_triples:
            plan.add((skolem(s), p, skolem(o)))
    return plan


def _ensure_stored(ports: Ports, mission_id: str, plan: Graph) -> None:
    """Store ``plan`` (as it runs, its changes applied) again if the embedded store lost the mission
    graph before it reached disk; what the journal replay put there already is part of it."""
    mgraph = vocab.mission_graph(mission_id)
    if not ports.graph.ask(load_query("store/mission-stored").text, {"missionGraph": mgraph}):
        ports.graph.add((s, p, o, mgraph) for s, p, o in plan)


def _propose_again(ports: Ports, rt: MissionRuntime) -> None:
    # Work left undone by a vehicle whose plan FAILED, not yet taken over, is proposed again (the
    # proposal itself, and a decline, are not persisted: docs/adaptation.md).
    for vv in rt.vehicles.values():
        # Only a FAILED plan: an ABORTED one may be the operator's choice, which proposes nothing.
        if vv.plan_state == PlanState.FAILED and rt.state.is_active and ports.settings.adaptation != "off":
            left = proposals.undone(rt, vv)
            if left:
                rt.proposals[vv.vehicle.iri] = Proposal(
                    vv.vehicle.iri, left, f"plan of {vv.codename} ended {vv.plan_state} (restored)"
                )
