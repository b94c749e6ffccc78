"""Work left undone, proposed and reassigned (docs/adaptation.md).

A vehicle whose plan failed, was aborted or lost contact leaves work: :func:`orphan` and
:func:`lost_contact` record it as a :class:`~.state.Proposal`; :func:`adapt` moves proposals
forward under the policy (``auto`` reassigns to a free capable vehicle, ``notify`` tells the
operator the candidates, ``off`` does nothing); :func:`reassign` is the operator's answer.
The change itself is applied by :mod:`mtrr_kg.mission.changes`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any, Literal

from rdflib import URIRef

from mtrr_kg import protocol, vocab
from mtrr_kg.errors import MissionError, MtrrError, StoreError, UnknownVehicle
from mtrr_kg.fleet import PlanState, VirtualVehicle
from mtrr_kg.mission import changes, handover
from mtrr_kg.mission.dispatch import units
from mtrr_kg.mission.ending import check_mission_end
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime, Proposal
from mtrr_kg.model import TaskState
from mtrr_kg.queries import run_select
from mtrr_kg.registry import Availability

log = logging.getLogger("mtrr_kg.manager")

Candidates = dict[str, tuple[str, list[int]]]  # vehicle IRI → (level, indexes of units it can take)


def reassigned(rt: MissionRuntime, iri: str) -> bool:
    """Whether action ``iri`` was copied to another vehicle by a reassignment."""
    return (None, vocab.PROV.wasDerivedFrom, URIRef(iri)) in rt.plan


def undone(rt: MissionRuntime, vv: VirtualVehicle) -> list[tuple[str, tuple[str, ...]]]:
    """The units of ``vv`` no reassignment has taken yet."""
    return [u for u in units(rt, vv) if not reassigned(rt, u[0])]


def orphan(ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, reason: str, trigger: str | None) -> None:
    """Record the work a vehicle whose plan ended left undone as a proposal (policy permitting)."""
    if ports.settings.adaptation == "off" or not rt.state.is_active:
        return
    left = units(rt, vv)
    if left:
        rt.proposals[vv.vehicle.iri] = Proposal(vv.vehicle.iri, left, reason, trigger)


def lost_contact(
    book: Book, ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, event_iri: str, description: str
) -> None:
    """An inferred mtrr:LostContact for a vehicle with a running plan: its work is proposed for
    reassignment; under ``auto`` its plan ends (ABORT sent, current task FAILED) and the work moves."""
    if ports.settings.adaptation == "off" or not rt.state.is_active or vv.finished:
        return
    left = units(rt, vv)
    if not left:
        return
    rt.proposals[vv.vehicle.iri] = Proposal(
        vv.vehicle.iri, left, f"lost contact with {vv.codename}: {description}", event_iri, lost=True
    )
    adapt(book, ports, rt)


def end_lost(book: Book, ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, reason: str) -> None:
    """End the plan of a vehicle that lost contact, before its work is reassigned: ABORT on its
    control topic (delivered if it comes back), current task FAILED, the rest SKIPPED.

    Its report held for a hand-over is committed first (or its commit under way waited for:
    mtrr_kg/mission/handover.py), so that the history ends with these states, not with that
    report's. Raises StoreError when that commit fails: nothing is ended then (the reassignment is
    deferred, :func:`_advance`)."""
    if vv.finished:
        return
    handover.settle(book, ports, vv.codename)
    now = ports.clock()
    cur = vv.current()
    rest = [t for t in vv.tasks[vv.cursor + 1 :] if not vv.states[t.task].is_final]
    ports.transport.publish(
        protocol.control_topic(vv.codename), protocol.control_message(rt.mission_id, "ABORT"), qos=1
    )
    vv.end(PlanState.FAILED, TaskState.FAILED)
    with ports.history.batch() as b:
        if cur is not None:
            b.set_task_state(rt.mission_id, cur.task, TaskState.FAILED, now)
        for t in rest:
            b.set_task_state(rt.mission_id, t.task, TaskState.SKIPPED, now)
    book.release(vv)
    ports.notify(
        "vehicle_plan_finished",
        rt.mission_id,
        vv.codename,
        {"outcome": vv.plan_state, "tasks": len(vv.tasks), "reason": reason},
    )


def candidates(book: Book, rt: MissionRuntime, proposal: Proposal) -> Candidates:
    """Vehicles of the mission able to take over units of ``proposal``, by the candidates query
    over plan, fleet and ontology: vehicle IRI → (level, indexes of the units it can take)."""
    from mtrr_kg.store.memory import MemoryStore
    from mtrr_kg.validation import plan_data_graph

    store = MemoryStore()
    try:
        store.load(plan_data_graph(rt.plan, book.fleet_graph).serialize(format="nt"), format="ntriples")
        out: Candidates = {}
        for i, (high, _steps) in enumerate(proposal.units):
            rows = run_select(
                store, "adaptation/candidates", action=URIRef(high), source=URIRef(proposal.source)
            )
            for row in rows:
                iri = str(row["vehicle"])
                indexes = out.setdefault(iri, (str(row["level"]), []))[1]
                if i not in indexes:
                    indexes.append(i)
        return out
    finally:
        store.close()


def free(book: Book, ports: Ports, rt: MissionRuntime, iri: str) -> bool:
    """A vehicle of the mission that can take work now: its plan completed, reachable."""
    vv = rt.vehicles.get(iri)
    if vv is None or vv.plan_state != PlanState.COMPLETED or iri in rt.proposals:
        return False
    if book.vehicle_mission.get(vv.codename) not in (None, rt.mission_id):
        return False  # it has joined another mission since
    return book.registry.state(vv.codename, ports.clock()) is Availability.AVAILABLE


def adapt(book: Book, ports: Ports, rt: MissionRuntime) -> None:
    """Move proposed work forward: under ``auto`` reassign what a free capable vehicle can take;
    under ``notify`` tell the operator the candidates (once per change of them); drop what no
    vehicle of the mission can ever take, or what waits when no vehicle is left running."""
    if not rt.state.is_active or not rt.proposals or ports.settings.adaptation == "off":
        return
    for source in list(rt.proposals):
        proposal = rt.proposals.get(source)
        if proposal is None:
            continue
        capable = _advance(book, ports, rt, source, proposal)
        if capable is not None:
            _tell(book, ports, rt, rt.proposals[source], capable)


def _advance(
    book: Book, ports: Ports, rt: MissionRuntime, source: str, proposal: Proposal
) -> Candidates | None:
    """Under ``auto``, reassign what can go now; then the candidates for what is left (None when
    nothing is left, the store refused, or the proposal was dropped)."""
    try:
        if ports.settings.adaptation == "auto":
            reassign_units(book, ports, rt, proposal, "manager", None)
        left = rt.proposals.get(source)
        if left is None:
            return None
        return candidates(book, rt, left)
    except StoreError as exc:
        # A store outage: the proposal stays, the next report or tick tries again.
        log.error("reassignment of the work of %s deferred: %s", source, exc)
        return None
    except MtrrError as exc:
        log.error("reassignment of the work of %s failed: %s", source, exc)
        dropped = rt.proposals.pop(source, None)
        ports.notify(
            "reassignment_impossible",
            rt.mission_id,
            rt.vehicles[source].codename,
            {"reason": str(exc), "actions": [u[0] for u in (dropped.units if dropped else [])]},
        )
        return None


def _tell(book: Book, ports: Ports, rt: MissionRuntime, proposal: Proposal, capable: Candidates) -> None:
    """Notify what became of ``proposal``: impossible (dropped), proposed or waiting — once per
    change of its candidates."""
    adaptation = ports.settings.adaptation
    codename = rt.vehicles[proposal.source].codename
    running = [iri for iri in capable if iri in rt.vehicles and not rt.vehicles[iri].finished]
    free_now = [iri for iri in capable if free(book, ports, rt, iri)]
    actions = [u[0] for u in proposal.units]
    if not capable or (not running and not free_now and adaptation == "auto"):
        rt.proposals.pop(proposal.source)
        ports.notify(
            "reassignment_impossible",
            rt.mission_id,
            codename,
            {
                "reason": proposal.reason,
                "actions": actions,
                "why": "no vehicle of the mission can take this work"
                if not capable
                else "no capable vehicle of the mission is left running or reachable",
            },
        )
        return
    names = tuple(sorted(rt.vehicles[iri].codename for iri in capable))
    seen = names + tuple(sorted(rt.vehicles[i].codename for i in free_now))
    if proposal.notified == seen:
        return
    proposal.notified = seen
    if adaptation == "notify":
        ports.notify(
            "reassignment_proposed", rt.mission_id, codename, _proposed(rt, proposal, capable, free_now)
        )
    else:
        ports.notify(
            "reassignment_waiting",
            rt.mission_id,
            codename,
            {
                "reason": proposal.reason,
                "actions": actions,
                "candidates": list(names),
                "why": "every capable vehicle is busy: the work goes to the first that is free",
            },
        )


def _proposed(
    rt: MissionRuntime, proposal: Proposal, capable: Candidates, free_now: list[str]
) -> dict[str, Any]:
    """The detail of a ``reassignment_proposed`` notification."""
    codename = rt.vehicles[proposal.source].codename
    actions = [u[0] for u in proposal.units]
    covered = {i for iri in capable for i in capable[iri][1]}
    proposed = best(rt, free_now, capable) if free_now else None
    return {
        "reason": proposal.reason,
        "trigger": proposal.trigger,
        "actions": actions,
        "candidates": [
            {
                "vehicle": rt.vehicles[iri].codename,
                "level": capable[iri][0],
                "free": iri in free_now,
                "actions": [actions[i] for i in capable[iri][1]],
            }
            for iri in sorted(capable, key=lambda i: rt.vehicles[i].codename)
        ],
        "uncovered": [actions[i] for i in range(len(actions)) if i not in covered],
        "accept": f"mtrr mission reassign {rt.mission_id} {codename}"
        + (f" --to {rt.vehicles[proposed].codename}" if proposed else " --to VEHICLE"),
    }


def best(rt: MissionRuntime, choices: list[str], capable: Mapping[str, tuple[str, list[int]]]) -> str:
    """The vehicle to take the work: the one that can take most of it; then one that plans
    onboard (it takes whole actions); then the first codename."""
    return min(
        choices,
        key=lambda iri: (-len(capable[iri][1]), capable[iri][0] != "high", rt.vehicles[iri].codename),
    )


def reassign_units(
    book: Book,
    ports: Ports,
    rt: MissionRuntime,
    proposal: Proposal,
    agent: Literal["manager", "operator"],
    target: VirtualVehicle | None,
) -> list[dict[str, Any]]:
    """Apply reassignments of ``proposal``'s units: to ``target`` (operator's choice) or to free
    capable vehicles, most units first. Returns the changes' details; the proposal keeps what is
    left (removed when nothing is)."""
    from mtrr_kg.adaptation import reassignment_change

    source_vv = rt.vehicles[proposal.source]
    if proposal.lost:
        # Judged lost, it may have gone on reporting since: take over only what is still undone.
        proposal.units = undone(rt, source_vv)
    done: list[dict[str, Any]] = []
    while proposal.units:
        capable = candidates(book, rt, proposal)
        if target is not None:
            choices = [target.vehicle.iri] if target.vehicle.iri in capable else []
        else:
            choices = [iri for iri in capable if free(book, ports, rt, iri)]
        if not choices:
            break
        chosen = best(rt, choices, capable)
        level, indexes = capable[chosen]
        change = reassignment_change(
            rt.plan,
            mission_id=rt.mission_id,
            mission_iri=rt.mission.iri,
            number=rt.changes + 1,
            source=proposal.source,
            target=chosen,
            level="high" if level == "high" else "low",
            units=[proposal.units[i] for i in indexes],
            agent=agent,
            policy=ports.settings.adaptation if agent == "manager" else "notify",
            time=ports.clock(),
            reason=proposal.reason,
            trigger=proposal.trigger,
            target_codename=rt.vehicles[chosen].codename,
        )
        changed = changes.validate_change(book, rt, change)
        if proposal.lost:
            # Only once the change is known to apply: a refused one leaves the vehicle its plan.
            end_lost(book, ports, rt, source_vv, proposal.reason)
            proposal.lost = False
        changes.commit_change(book, ports, rt, change, changed)
        done.append({"number": change.number, **change.detail})
        proposal.units = [u for i, u in enumerate(proposal.units) if i not in indexes]
        if target is not None:
            break
    if not proposal.units:
        rt.proposals.pop(proposal.source, None)
    if done:
        ports.observers.tasks_changed(
            rt.mission_id
        )  # after the proposal went: its change was notified before
    return done


def reassign(
    book: Book, ports: Ports, rt: MissionRuntime, vehicle: str, to: str | None, decline: bool
) -> dict[str, Any]:
    """The operator's answer to a proposal (see :meth:`MissionManager.reassign
    <mtrr_kg.mission.front.MissionManager.reassign>`); ``rt`` is active."""

    mission_id = rt.mission_id
    source = rt.by_codename(vehicle)
    if source is None:
        raise UnknownVehicle(f"vehicle {vehicle} is not in mission {mission_id!r}")
    proposal = _proposal_for(rt, source, vehicle, decline)
    if decline:
        del rt.proposals[source.vehicle.iri]
        ports.notify(
            "reassignment_declined", mission_id, vehicle, {"actions": [u[0] for u in proposal.units]}
        )
        check_mission_end(book, ports, rt)
        return {"mission": mission_id, "changes": [], "pending": []}
    target = _target(book, rt, to) if to is not None else None
    done = reassign_units(book, ports, rt, proposal, "operator", target)
    if not done:
        raise _nothing_reassigned(book, rt, proposal, vehicle, to)
    check_mission_end(book, ports, rt)
    left = rt.proposals.get(source.vehicle.iri)
    return {
        "mission": mission_id,
        "changes": done,
        "pending": [] if left is None else [u[0] for u in left.units],
    }


def _proposal_for(rt: MissionRuntime, source: VirtualVehicle, vehicle: str, decline: bool) -> Proposal:
    """The open proposal for ``source``'s work; a vehicle whose plan failed or was aborted gets one
    made now (the operator reassigns it unasked). MissionError when there is nothing to move."""
    proposal = rt.proposals.get(source.vehicle.iri)
    if proposal is None and source.plan_state in (PlanState.FAILED, PlanState.ABORTED) and not decline:
        left = undone(rt, source)
        if left:
            proposal = Proposal(
                source.vehicle.iri, left, f"operator reassigns the work of {vehicle} ({source.plan_state})"
            )
            rt.proposals[source.vehicle.iri] = proposal
    if proposal is None:
        raise MissionError(
            f"nothing of {vehicle} is proposed for reassignment in mission {rt.mission_id!r} "
            f"(its plan is {source.plan_state})"
        )
    return proposal


def _target(book: Book, rt: MissionRuntime, to: str) -> VirtualVehicle:
    """The vehicle the operator named to take the work; MissionError when it cannot."""
    mission_id = rt.mission_id
    target = rt.by_codename(to)
    if target is None:
        raise UnknownVehicle(f"vehicle {to} is not in mission {mission_id!r}")
    if target.plan_state in (PlanState.FAILED, PlanState.ABORTED) or target.vehicle.iri in rt.proposals:
        raise MissionError(
            f"{to} cannot take work: its plan in mission {mission_id!r} is {target.plan_state}"
        )
    if rt.mode == "full" and not target.finished:
        raise MissionError(
            f"{to} is busy and mission {mission_id!r} runs in full mode (each vehicle holds its "
            "whole plan): only a vehicle that completed its plan can take more"
        )
    if book.vehicle_mission.get(target.codename) not in (None, mission_id):
        raise MissionError(f"{to} has joined mission {book.vehicle_mission[target.codename]!r}")
    return target


def _nothing_reassigned(
    book: Book, rt: MissionRuntime, proposal: Proposal, vehicle: str, to: str | None
) -> MissionError:
    capable = candidates(book, rt, proposal)
    names = sorted(rt.vehicles[iri].codename for iri in capable if iri in rt.vehicles)
    if to is not None:
        return MissionError(
            f"{to} cannot take over the work of {vehicle} "
            f"(capable vehicles of the mission: {', '.join(names) or 'none'})"
        )
    return MissionError(
        f"no capable vehicle of mission {rt.mission_id!r} is free now for the work of {vehicle} "
        f"(capable: {', '.join(names) or 'none'}; name one with --to to queue it after its own)"
    )
