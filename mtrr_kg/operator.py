"""The operator command channel: ``mtrr/operator/{name}/commands`` (and the legacy shared
``mtrr/operator/commands``) in, ``mtrr/operator/replies/{id}`` out.

:class:`CommandChannel` is the manager side: it turns each command into one manager call and replies
with the result or the error; it never raises into the transport. :class:`OperatorClient` is the
operator side (``mtrr mission …``): it sends a command and waits for the reply on a transport whose
handlers run on another thread (MQTT).
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from mtrr_kg import protocol
from mtrr_kg.errors import InputError, MessageError, MtrrError, TransportError, UnknownName
from mtrr_kg.protocol import CommandRejected, OperatorCommand, Reply
from mtrr_kg.transport.base import Subscription, Transport

if TYPE_CHECKING:  # the manager side; the client side (OperatorClient, `mtrr mission ...`) needs none of it
    from mtrr_kg.manager import MissionManager, Mode, StartResult

log = logging.getLogger(__name__)

_request_ids = itertools.count(1)

#: ``answer(ok, error, result)``: how a command's outcome is delivered (an MQTT reply, an HTTP answer).
Answer = Callable[[bool, "str | None", Mapping[str, Any]], None]
#: ``hook(command, via, operator, ok, error, result)``, see :meth:`CommandChannel.audit`.
AuditHook = Callable[[OperatorCommand, str, "str | None", bool, "str | None", Mapping[str, Any]], None]


class CommandChannel:
    """Serves operator commands for one manager.

    Commands: ``start`` (``plan`` Turtle text, optional ``fleet`` Turtle text and ``mode``),
    ``abort`` (``mission``, optional ``vehicle``), ``pause``, ``resume``, ``status`` (optional
    ``mission``), ``list``; ``reassign`` (``mission``, ``vehicle``, optional ``to`` or ``decline``)
    and ``edit`` (``mission``, ``vehicle``, ``edit``, ``action``/``after``/``actions``), see
    docs/adaptation.md; the fleet registry's ``fleet_load`` (``fleet`` Turtle text),
    ``fleet_list``, ``fleet_show`` and ``fleet_remove`` (``vehicle`` codename), ``fleet_status``
    (optional ``refresh`` true). A refused start is a reply with ``ok`` false and the explanation.

    A start that waits for vehicles to answer a state request, and ``fleet_status`` with
    ``refresh``, are replied to later, when the manager decides them (on an answer or on its tick):
    the channel never blocks the transport's thread.

    With ``background`` (``mtrr serve``), commands run one at a time, in arrival order, on a worker
    thread of their own: the transport's thread only parses a command and queues it, so reports and
    MQTT keepalives go on while a large start is read and validated (issue 14, item 6). At most
    ``max_queued`` commands wait; beyond, a command is refused at once ("busy"). Without it (tests,
    in-process runs) a command runs on the caller's thread and is replied to before it returns.
    """

    def __init__(
        self,
        manager: MissionManager,
        transport: Transport,
        *,
        background: bool = False,
        max_queued: int = 16,
    ) -> None:
        self.manager = manager
        self.transport = transport
        self.background = background
        self.max_queued = max_queued
        self._executor: ThreadPoolExecutor | None = None
        self._queued = 0
        self._queue_lock = threading.Lock()
        self._subs: list[Subscription] = []
        self._audit: list[AuditHook] = []
        self._handlers: dict[str, Callable[[OperatorCommand], Mapping[str, Any]]] = {
            "start": self._start,
            "abort": self._abort,
            "pause": lambda c: self.manager.pause(_need_mission(c)),
            "resume": lambda c: self.manager.resume(_need_mission(c)),
            "status": self._status,
            "list": self._status,
            "fleet_load": self._fleet_load,
            "fleet_list": lambda c: {"vehicles": self.manager.fleet_list()},
            "fleet_show": lambda c: self.manager.fleet_show(_need_vehicle(c)),
            "fleet_remove": self._fleet_remove,
            "fleet_status": lambda c: {"vehicles": self.manager.fleet_status()},
            "reassign": self._reassign,
            "edit": self._edit,
        }

    def attach(self) -> None:
        if self.background and self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mtrr-commands")
        if not self._subs:
            self._subs = [
                self.transport.subscribe(topic, self.on_command, qos=1)
                for topic in (protocol.COMMANDS, protocol.OPERATOR_COMMANDS)
            ]

    def detach(self, *, keep_session: bool = False) -> None:
        """Stop taking commands; ``keep_session`` leaves the broker subscriptions in place (shutdown).
        A command already queued or running is finished (and replied to)."""
        for sub in self._subs:
            self.transport.unsubscribe(sub, keep_session=keep_session)
        self._subs = []
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def on_command(self, topic: str, payload: bytes) -> None:
        """Transport handler; replies to every command that names a request id, never raises.

        The command's :attr:`~mtrr_kg.protocol.OperatorCommand.operator` is taken from ``topic``
        (``mtrr/operator/{name}/commands``; ``anonymous`` on the legacy shared topic), logged with
        the command and given back in the reply. A name that is a registered vehicle's codename is
        refused: the broker ACL's ``%u`` pattern lets every account write its own operator topic,
        and a vehicle's account must not command."""
        try:
            operator = protocol.operator_of(topic)
        except MessageError as exc:
            log.warning("refused operator command: %s", exc)
            return
        try:
            command = replace(protocol.parse_command(payload), operator=operator)
        except CommandRejected as exc:
            log.warning("refused operator command from %s: %s", operator, exc)
            if exc.request_id is not None:
                self._reply(exc.request_id, False, exc.message, {}, operator)
            return
        except MessageError as exc:
            log.warning("refused operator command from %s: %s", operator, exc)
            return
        if operator in self.manager.codename_iris:
            log.warning("refused operator command %s: %r is a vehicle's codename", command.command, operator)
            self._reply(
                command.request_id,
                False,
                f"operator {operator!r} is the codename of a vehicle: vehicles cannot send operator commands",
                {},
                operator,
            )
            return
        log.info("operator command %s (request %s) from %s", command.command, command.request_id, operator)
        executor = self._executor
        if executor is None:
            self._run(command)
            return
        with self._queue_lock:
            busy = self._queued >= self.max_queued
            if not busy:
                self._queued += 1
        if busy:
            log.warning("refused operator command %s: %d already queued", command.command, self.max_queued)
            self._reply(
                command.request_id,
                False,
                f"the manager is busy: {self.max_queued} operator commands are already waiting; try again",
                {},
                command.operator,
            )
            return
        try:
            executor.submit(self._run_queued, command)
        except RuntimeError:  # shut down meanwhile (detach): the manager is stopping
            with self._queue_lock:
                self._queued -= 1
            self._reply(command.request_id, False, "the manager is stopping", {}, command.operator)

    def _run_queued(self, command: OperatorCommand) -> None:
        try:
            self._run(command)
        finally:
            with self._queue_lock:
                self._queued -= 1

    def _run(self, command: OperatorCommand) -> None:
        """Execute one parsed MQTT command and reply (now, or later for a deferred one); never raises."""
        rid, who = command.request_id, command.operator

        def answer(ok: bool, error: str | None, result: Mapping[str, Any]) -> None:
            try:
                self._reply(rid, ok, error, result, who)
            except Exception:  # a failed reply (transport closed) must not kill the worker
                log.exception("operator command %s: no reply could be sent", command.command)

        self.run(command, answer)

    def audit(self, hook: AuditHook) -> None:
        """Call ``hook(command, via, operator, ok, error, result)`` with the outcome of every command
        this channel runs, before it is answered (mtrr_kg/audit.py records them)."""
        self._audit.append(hook)

    def run(
        self,
        command: OperatorCommand,
        answer: Answer,
        *,
        via: str = "mqtt",
        operator: str | None = None,
    ) -> None:
        """Run one command and call ``answer(ok, error, result)`` exactly once: at once, or later for
        a start that waits for vehicles (or a refreshed fleet status). ``operator`` names who sent it
        (the console's token name; else the command's own ``operator``, from its MQTT topic, else
        anonymous); every outcome goes to the audit hooks first. Never raises."""
        who = operator or getattr(command, "operator", None)

        def done(ok: bool, error: str | None, result: Mapping[str, Any]) -> None:
            for hook in self._audit:
                try:
                    hook(command, via, who, ok, error, result)
                except Exception:  # an audit failure is logged, never a lost answer
                    log.exception("audit of operator command %s failed", command.command)
            answer(ok, error, result)

        if not self._deferred(command, done):
            done(*self.execute(command))

    def _deferred(self, command: OperatorCommand, reply: Answer) -> bool:
        """Run a command whose reply may come later (a start, a refreshed fleet status); True when
        it was handled here (replied now, or to be replied by the manager's callback)."""
        try:
            if command.command == "start":
                plan, fleet, mode = _start_args(command, self.manager.mode)
                result = self.manager.start_mission(
                    plan,
                    fleet,
                    mode=mode,
                    on_done=lambda r: reply(*_outcome(_start_result(r))),
                )
                if not result.pending:
                    reply(*_outcome(_start_result(result)))
                return True
            if command.command == "fleet_status" and command.args.get("refresh") is True:
                rows = self.manager.fleet_status(
                    refresh=True, on_done=lambda rows: reply(True, None, {"vehicles": rows})
                )
                if rows is not None:
                    reply(True, None, {"vehicles": rows})
                return True
        except MtrrError as exc:
            reply(False, str(exc), error_result(exc))
            return True
        except Exception as exc:  # the channel must outlive any bug in one command
            log.exception("operator command %s failed", command.command)
            reply(False, f"internal error: {exc}", {})
            return True
        return False

    def execute(self, command: OperatorCommand) -> tuple[bool, str | None, Mapping[str, Any]]:
        """Run one command: (ok, error, result)."""
        handler = self._handlers.get(command.command)
        if handler is None:
            return (
                False,
                f"unknown command {command.command!r} (known: {', '.join(sorted(self._handlers))})",
                {"error_kind": "unknown_name"},
            )
        try:
            result = handler(command)
        except MtrrError as exc:
            return False, str(exc), error_result(exc)
        except Exception as exc:  # the channel must outlive any bug in one command
            log.exception("operator command %s failed", command.command)
            return False, f"internal error: {exc}", {}
        return _outcome(result)

    def _reply(
        self,
        request_id: str,
        ok: bool,
        error: str | None,
        result: Mapping[str, Any],
        operator: str | None = None,
    ) -> None:
        self.transport.publish(
            protocol.reply_topic(request_id),
            protocol.reply_message(request_id, ok, error, result, operator),
            qos=1,
        )

    def _start(self, c: OperatorCommand) -> Mapping[str, Any]:
        """A start run by :meth:`execute`: the result as it is now (``pending`` when it waits)."""
        plan, fleet, mode = _start_args(c, self.manager.mode)
        return _start_result(self.manager.start_mission(plan, fleet, mode=mode))

    def _fleet_load(self, c: OperatorCommand) -> Mapping[str, Any]:
        text = c.args.get("fleet")
        if not isinstance(text, str):
            raise MessageError("operator command 'fleet_load': field 'fleet' (Turtle text) is required")
        from mtrr_kg.start_check import read_plan_input

        # Within the manager's limits, like a start's fleet (bytes, triples, lists)
        vehicles = self.manager.load_fleet(read_plan_input(text, "fleet", self.manager.limits))
        return {"loaded": sorted(v.codename for v in vehicles.values())}

    def _fleet_remove(self, c: OperatorCommand) -> Mapping[str, Any]:
        vehicle = self.manager.remove_vehicle(_need_vehicle(c))
        return {"removed": vehicle.codename, "iri": vehicle.iri}

    def _abort(self, c: OperatorCommand) -> Mapping[str, Any]:
        # The schema refuses a malformed vehicle; checked again here so that no caller of execute()
        # can widen a one-vehicle abort to the whole mission.
        return self.manager.abort(_need_mission(c), _optional_text(c, "vehicle"))

    def _reassign(self, c: OperatorCommand) -> Mapping[str, Any]:
        to = _optional_text(c, "to")
        decline = c.args.get("decline", False)
        if not isinstance(decline, bool):
            raise MessageError("operator command 'reassign': field 'decline' must be true or false")
        return self.manager.reassign(_need_mission(c), _need_vehicle(c), to=to, decline=decline)

    def _edit(self, c: OperatorCommand) -> Mapping[str, Any]:
        kind = _optional_text(c, "edit")
        if kind is None:
            raise MessageError("operator command 'edit': field 'edit' (insert, replace or skip) is required")
        actions = _optional_text(c, "actions")
        return self.manager.edit_plan(
            _need_mission(c),
            _need_vehicle(c),
            kind,
            action=_optional_text(c, "action"),
            after=_optional_text(c, "after"),
            actions=actions,
        )

    def _status(self, c: OperatorCommand) -> Mapping[str, Any]:
        return {"missions": self.manager.status(c.mission)}


def error_result(exc: MtrrError) -> dict[str, Any]:
    """The ``result`` of an error reply: ``error_kind`` tells the operator's CLI an unknown name
    (``unknown_name``: mission, vehicle) or unreadable command input (``bad_input``) from a refusal
    (no kind), so that it exits 2 or 1 as docs/cli.md says."""
    if isinstance(exc, UnknownName):
        return {"error_kind": "unknown_name"}
    if isinstance(exc, InputError):
        return {"error_kind": "bad_input"}
    return {}


def _start_args(c: OperatorCommand, default_mode: Mode) -> tuple[str, str | None, Mode]:
    plan = c.args.get("plan")
    if not isinstance(plan, str):
        raise MessageError("operator command 'start': field 'plan' (Turtle text) is required")
    fleet = c.args.get("fleet")
    mode = c.args.get("mode", default_mode)
    if mode not in ("task", "full"):
        raise MessageError(f"operator command 'start': field 'mode' must be task or full, not {mode!r}")
    return plan, fleet if isinstance(fleet, str) else None, "full" if mode == "full" else "task"


def _start_result(result: StartResult) -> dict[str, Any]:
    return {
        "accepted": result.accepted,
        "pending": list(result.pending),
        "mission": result.mission_id,
        "explanation": result.explain(),
        # The SHACL report in the words of `mtrr validate` (the console shows it on a refusal).
        "validation": result.report.text()
        if result.report is not None and not result.report.conforms
        else None,
        "reasons": list(result.reasons),
        "first_tasks": dict(result.first_tasks),
        "dropped": list(result.dropped),
        "availability": dict(result.availability),
        "timings_ms": {k: round(v, 3) for k, v in result.timings.items()},
    }


def _outcome(result: Mapping[str, Any]) -> tuple[bool, str | None, Mapping[str, Any]]:
    """(ok, error, result) of a handler's result: a start not accepted (and not pending) is an error."""
    if result.get("accepted") is False and not result.get("pending"):
        return False, str(result.get("explanation")), result
    return True, None, result


def _need_vehicle(c: OperatorCommand) -> str:
    vehicle = c.args.get("vehicle")
    if not isinstance(vehicle, str) or not vehicle:
        raise MessageError(f"operator command {c.command!r}: field 'vehicle' (a codename) is required")
    return vehicle


def _optional_text(c: OperatorCommand, name: str) -> str | None:
    value = c.args.get(name)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise MessageError(f"operator command {c.command!r}: field {name!r} must be a non-empty string")
    return value


def _need_mission(c: OperatorCommand) -> str:
    if not c.mission:
        raise MessageError(f"operator command {c.command!r}: field 'mission' is required")
    return c.mission


class OperatorClient:
    """Sends operator commands and waits for replies (for transports that deliver on their own thread)."""

    def __init__(self, transport: Transport, *, timeout: float = 10.0, operator: str | None = None) -> None:
        """``operator``: send on ``mtrr/operator/{operator}/commands`` (the broker user name, for an
        ACL that proves identity); None: the legacy shared topic (the manager sees ``anonymous``)."""
        self.transport = transport
        self.timeout = timeout
        self.topic = protocol.COMMANDS if operator is None else protocol.operator_commands_topic(operator)

    def request(self, command: str, mission: str | None = None, **args: Any) -> Reply:
        """Send ``command`` and return the manager's reply; TransportError when none comes in time."""
        request_id = f"op-{os.getpid()}-{int(time.time() * 1000)}-{next(_request_ids)}"
        got: list[Reply] = []
        done = threading.Event()

        def on_reply(topic: str, payload: bytes) -> None:
            try:
                got.append(protocol.parse_reply(topic, payload))
            except MessageError as exc:
                log.warning("unreadable reply: %s", exc)
                return
            done.set()

        sub = self.transport.subscribe(protocol.reply_topic(request_id), on_reply, qos=1)
        try:
            self.transport.publish(
                self.topic, protocol.command_message(request_id, command, mission, **args), qos=1
            )
            if not done.wait(self.timeout):
                raise TransportError(
                    f"no reply to {command!r} within {self.timeout:g} s: "
                    "is `mtrr serve` running on this broker?"
                )
            return got[0]
        finally:
            self.transport.unsubscribe(sub)
