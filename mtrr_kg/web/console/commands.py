"""The console's commands: each one a POST answered with the manager's result, and audited.

``POST /console/api/command`` takes a JSON object ``{"command": NAME, ...}``:

- ``start``: ``plan`` (Turtle text), optional ``fleet`` (Turtle text) and ``mode`` (task, full); or,
  instead of ``plan``, a QGroundControl / Neptus file as ``plan_file`` (base64), ``plan_name`` (its
  file name, which gives the format) and ``vehicles`` (``CODENAME`` for a ``.plan``,
  ``NEPTUS_ID=CODENAME, …`` for Neptus), converted as ``mtrr import`` converts it
  (docs/interchange.md) — vehicle IRIs from the uploaded fleet, else from the fleet registry;
- ``pause`` / ``resume``: ``mission``;
- ``abort``: ``mission``, optional ``vehicle`` (only that vehicle's plan);
- ``reassign``: ``mission``, ``vehicle`` (whose work), optional ``to`` (the chosen vehicle) or
  ``decline`` (true);
- ``acknowledge``: ``alert`` (its number).

Every command but ``acknowledge`` runs through the same :meth:`CommandChannel.run` as the MQTT
command channel (so the same checks, results and audit), on a worker thread (a start validates a plan
and may wait for vehicles to answer: never on the event loop). The answer is
``{"ok": bool, "error": str|null, "result": {...}}`` with status 200 when the manager answered (even a
refusal: the refusal *is* the answer), 400 for a malformed request, 401/403 for access, 413 for an
upload above the plan limit, 504 when the manager did not answer in time.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import itertools
import json
import logging
import re
from collections.abc import Mapping
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import JSONResponse

from mtrr_kg.audit import AuditLog
from mtrr_kg.errors import InputError
from mtrr_kg.operator import CommandChannel
from mtrr_kg.protocol import OperatorCommand
from mtrr_kg.web.console.sessions import Refused, Sessions
from mtrr_kg.web.console.state import ConsoleState

log = logging.getLogger(__name__)

#: Commands the console offers (the MQTT channel has more: status, fleet_*, edit).
CHANNEL_COMMANDS = ("start", "pause", "resume", "abort", "reassign")
COMMANDS = (*CHANNEL_COMMANDS, "acknowledge")
#: Seconds to wait for the manager's answer (a start may wait for vehicles' fresh states).
ANSWER_TIMEOUT = 60.0

_ids = itertools.count(1)


def answer(ok: bool, error: str | None, result: Mapping[str, Any], status: int = 200) -> JSONResponse:
    return JSONResponse({"ok": ok, "error": error, "result": dict(result)}, status_code=status)


def refused(exc: Refused) -> JSONResponse:
    return answer(False, exc.message, {}, exc.status)


async def read_json(request: Request, limit: int) -> dict[str, Any]:
    """The request's JSON object, read up to ``limit`` bytes; :class:`Refused` (400, 413) otherwise."""
    if "application/json" not in request.headers.get("content-type", ""):
        raise Refused(400, "send the command as JSON (Content-Type: application/json)")
    size = 0
    chunks: list[bytes] = []
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise Refused(413, f"request larger than {limit} bytes (the plan limit, --max-plan-bytes)")
        chunks.append(chunk)
    try:
        body = json.loads(b"".join(chunks) or b"null")
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise Refused(400, f"the request is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise Refused(400, "the request must be a JSON object with a 'command' field")
    return body


def _text(body: Mapping[str, Any], name: str, *, required: bool = False) -> str | None:
    value = body.get(name)
    if value is None or value == "":
        if required:
            raise Refused(400, f"field {name!r} is required")
        return None
    if not isinstance(value, str):
        raise Refused(400, f"field {name!r} must be a string")
    return value


def channel_command(body: Mapping[str, Any]) -> OperatorCommand:
    """The :class:`OperatorCommand` the MQTT channel would receive for this console request."""
    name = body.get("command")
    if name not in CHANNEL_COMMANDS:
        raise Refused(400, f"unknown command {name!r} (known: {', '.join(COMMANDS)})")
    args: dict[str, Any] = {}
    mission = _text(body, "mission", required=name != "start")
    if name == "start":
        args["plan"] = _text(body, "plan", required=True)
        for key in ("fleet", "mode"):
            if (value := _text(body, key)) is not None:
                args[key] = value
    elif name == "abort":
        if (vehicle := _text(body, "vehicle")) is not None:
            args["vehicle"] = vehicle
    elif name == "reassign":
        args["vehicle"] = _text(body, "vehicle", required=True)
        if (to := _text(body, "to")) is not None:
            args["to"] = to
        decline = body.get("decline", False)
        if not isinstance(decline, bool):
            raise Refused(400, "field 'decline' must be true or false")
        if decline:
            args["decline"] = True
    return OperatorCommand(f"console-{next(_ids)}", str(name), mission, args)


def convert_upload(body: dict[str, Any], registry: Mapping[str, str]) -> None:
    """Turn an uploaded QGroundControl / Neptus ``plan_file`` of a start into ``plan`` (Turtle), in
    place; ``registry`` maps the manager's codenames to IRIs (the uploaded ``fleet`` wins).

    Raises:
        Refused: 400 naming what is wrong (the importer's own explanation for a file it refuses).
    """
    encoded = body.pop("plan_file", None)
    if encoded is None:
        return
    from mtrr_kg.interchange import fleet_codenames, is_foreign_plan, load_plan
    from mtrr_kg.plan import read_rdf

    name = _text(body, "plan_name", required=True) or ""
    if not is_foreign_plan(name):
        raise Refused(400, f"plan_name {name!r}: expected a .plan, .nmisz or .nmis file")
    if not isinstance(encoded, str):
        raise Refused(400, "field 'plan_file' must be base64 text")
    vehicles = [v for v in re.split(r"[,\s]+", _text(body, "vehicles") or "") if v]
    if not vehicles:
        raise Refused(400, f"{name}: give the vehicles (CODENAME, or NEPTUS_ID=CODENAME for Neptus)")
    try:
        data = base64.b64decode(encoded, validate=True)
        fleet_text = _text(body, "fleet")
        fleet = fleet_codenames(read_rdf(fleet_text, name="fleet")) if fleet_text else dict(registry)
        graph = load_plan(data, name, vehicles=vehicles, fleet=fleet)
    except binascii.Error:
        raise Refused(400, "field 'plan_file' is not base64") from None
    except InputError as exc:
        raise Refused(400, str(exc)) from None
    body["plan"] = graph.serialize(format="turtle")
    body.pop("plan_name", None)
    body.pop("vehicles", None)


class Commands:
    """The command endpoint's logic, over one station's channel, audit and console state."""

    def __init__(
        self,
        channel: CommandChannel,
        audit: AuditLog,
        state: ConsoleState,
        sessions: Sessions,
        *,
        max_body: int,
    ) -> None:
        self.channel = channel
        self.audit = audit
        self.state = state
        self.sessions = sessions
        self.max_body = max_body

    async def handle(self, request: Request) -> JSONResponse:
        try:
            operator = self.sessions.check_command(request)
            body = await read_json(request, self.max_body)
            if body.get("command") == "acknowledge":
                return await run_in_threadpool(self._acknowledge, operator, body)
            if body.get("command") == "start" and "plan_file" in body:
                registry = {str(r["codename"]): str(r["iri"]) for r in self.channel.manager.fleet_list()}
                await run_in_threadpool(convert_upload, body, registry)
            command = channel_command(body)
        except Refused as exc:
            return refused(exc)
        return await self._run(command, operator)

    async def _run(self, command: OperatorCommand, operator: str) -> JSONResponse:
        loop = asyncio.get_running_loop()
        done: asyncio.Future[tuple[bool, str | None, Mapping[str, Any]]] = loop.create_future()

        def on_answer(ok: bool, error: str | None, result: Mapping[str, Any]) -> None:
            # Called once, on a worker thread, or later on the manager's thread for a start that
            # waited for vehicles.
            def settle() -> None:
                if not done.done():
                    done.set_result((ok, error, result))

            loop.call_soon_threadsafe(settle)

        await run_in_threadpool(self.channel.run, command, on_answer, via="console", operator=operator)
        try:
            ok, error, result = await asyncio.wait_for(asyncio.shield(done), ANSWER_TIMEOUT)
        except TimeoutError:
            return answer(False, f"no answer from the manager within {ANSWER_TIMEOUT:g} s", {}, 504)
        return answer(ok, error, result)

    def _acknowledge(self, operator: str, body: Mapping[str, Any]) -> JSONResponse:
        alert = body.get("alert")
        if not isinstance(alert, int) or isinstance(alert, bool):
            return answer(False, "field 'alert' (an alert number) is required", {}, 400)
        try:
            acked = self.state.acknowledge(alert, operator)
        except KeyError:
            self.audit.record(
                operator,
                "acknowledge",
                via="console",
                args={"alert": alert},
                ok=False,
                result="no such alert",
            )
            return answer(False, f"no alert {alert} (it may have left the console's list)", {})
        self.audit.record(
            operator,
            "acknowledge",
            via="console",
            mission=acked.get("mission"),
            vehicle=acked.get("vehicle"),
            args={"alert": alert, "kind": acked.get("kind")},
            ok=True,
            result=f"alert {alert} ({acked.get('kind')}) acknowledged by {acked.get('acknowledged')}",
        )
        return answer(True, None, {"alert": acked})
