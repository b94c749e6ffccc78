"""The MAVLink bridge core: one MAVLink vehicle speaking the manager's protocol (docs/bridges.md).

:class:`MavlinkBridge` is a steppable state machine, with no socket and no thread: it is fed the
manager's messages (:meth:`~MavlinkBridge.on_tasks`, :meth:`~MavlinkBridge.on_control`), MAVLink
messages (:meth:`~MavlinkBridge.on_mavlink`) and the time (:meth:`~MavlinkBridge.tick`; every input
takes ``now``, seconds of a monotonic clock), and it queues what to send: MAVLink messages for the
vehicle (:meth:`~MavlinkBridge.take_for_vehicle`) and protocol messages for the broker
(:meth:`~MavlinkBridge.take_for_broker`). :mod:`mtrr_kg.bridge.runner` wraps it in an I/O loop.

Behaviour:

- A task is queued, then uploaded as a mission (:mod:`~mtrr_kg.bridge.mission_upload`) and started
  with MAV_CMD_MISSION_START; tasks run one at a time, in the order received (a full plan in ``seq``
  order, replacing what was still queued of that mission). A task seen before (same mission and
  task id, whatever became of it) is ignored: it is never uploaded twice.
- RUNNING (progress 0) once the start is acknowledged; RUNNING with the share of NAV items passed as
  MISSION_CURRENT moves on; COMPLETED when the last NAV item is reached (MISSION_ITEM_REACHED, or a
  MISSION_CURRENT saying the mission is complete, which a restarted bridge may see instead); FAILED
  when the task cannot be mapped, the upload fails (MAV_MISSION_RESULT or no answer) or the start is
  refused (MAV_RESULT) — the reason is in the report's extra ``reason`` field and in a
  ``MAVLINK_FAILURE`` event.
- State vectors from telemetry (:mod:`~mtrr_kg.bridge.telemetry`) at most ``state_rate_hz``, and
  one at once on REPORT_STATE. ABORT → the configured safe action, then ABORTED; PAUSE/RESUME →
  MAV_CMD_DO_PAUSE_CONTINUE.
- No HEARTBEAT for ``heartbeat_timeout``: the link is lost and the bridge is silent (no state
  vector, no answer, no upload) until a HEARTBEAT comes back; an upload cut by the loss starts over.
- Messages from another system are counted and ignored; garbage (BAD_DATA) is counted.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter, deque
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from mtrr_kg import protocol
from mtrr_kg.bridge.commands import CommandExchange
from mtrr_kg.bridge.config import BridgeConfig
from mtrr_kg.bridge.health import StatusTexts, status_failure
from mtrr_kg.bridge.items import TaskRefused, items_for_task, placeholder_home
from mtrr_kg.bridge.mission_upload import MissionUpload
from mtrr_kg.bridge.reports import Outgoing, Reports
from mtrr_kg.bridge.state import FINAL_PHASES, BridgeState, Phase, TaskRecord, task_key
from mtrr_kg.bridge.telemetry import TELEMETRY_TYPES, Telemetry
from mtrr_kg.errors import MessageError
from mtrr_kg.model import TaskStatus

__all__ = ["CONTROL_COMMANDS", "START_CHECK_SECONDS", "MavlinkBridge", "Outgoing", "kind_of_mav_type"]

log = logging.getLogger(__name__)

#: Seconds after the link comes up to wait for a MISSION_CURRENT before starting again a task whose
#: start a restart left unacknowledged.
START_CHECK_SECONDS = 3.0
#: Control commands the bridge obeys: the protocol's, plus PAUSE/RESUME (docs/bridges.md).
CONTROL_COMMANDS = ("ABORT", "REPORT_STATE", "PAUSE", "RESUME")
_NOT_VEHICLES = {mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL}


def kind_of_mav_type(mav_type: int) -> str:
    """The fleet class of a HEARTBEAT's MAV_TYPE: a submarine is an AUV, anything else a USV."""
    return "AUV" if mav_type == mavlink2.MAV_TYPE_SUBMARINE else "USV"


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink2.enums[enum].get(value)
    return entry.name if entry is not None else f"{enum} {value}"


class MavlinkBridge:
    """The bridge for one vehicle. Not thread-safe: the runner serialises every call."""

    def __init__(
        self,
        config: BridgeConfig,
        state: BridgeState | None = None,
        *,
        wall: Callable[[], datetime] = lambda: datetime.now(UTC),
        run_id: str | None = None,
    ) -> None:
        self.config = config
        self.codename = config.codename
        self.state = state if state is not None else BridgeState.load(config.state_file)
        self.wall = wall
        self.run_id = run_id or f"{int(wall().timestamp() * 1000) % 2**40:010x}"
        # Through self.wall, which a test may replace after construction.
        self.reports = Reports(config.codename, self.run_id, self.state, lambda: self.wall())
        self.mav = mavlink2.MAVLink(
            None, srcSystem=config.source_system, srcComponent=config.source_component
        )
        self.system_id = config.system_id
        self.component_id: int | None = None  # the autopilot's, from its first HEARTBEAT
        self.kind = config.kind
        self.autopilot: int | None = None
        self.telemetry = Telemetry(
            kind=config.kind or "USV",
            depth_source=config.depth_source,
            fluid_density=config.fluid_density,
            surface_pressure_hpa=config.surface_pressure_hpa,
        )
        self.last_heartbeat: float | None = None
        self.system_status: int | None = None
        self.status_texts = StatusTexts()
        self.link_up = False
        self.upload: MissionUpload | None = None
        self.command: CommandExchange | None = None
        self.commands: deque[CommandExchange] = deque()
        #: bad_data, other_system, messages, duplicate_tasks, refused, uploads, resent, link_lost …
        self.counters: Counter[str] = Counter()
        #: Seconds each accepted upload took, MISSION_COUNT to MISSION_ACK.
        self.upload_times: list[float] = []
        self._to_vehicle: list[Any] = []
        self._next_state = 0.0
        self._next_gcs_beat = 0.0
        self._position_time: datetime | None = None
        self._acks_unsaved = False
        self._confirm_start = False
        self._linked_at = 0.0
        self._replay = dict(self.state.unacked)
        self._restore()

    # --- outputs ---------------------------------------------------------------------------------

    def take_for_vehicle(self) -> list[Any]:
        """MAVLink messages to send to the vehicle, in order (and forget them)."""
        out, self._to_vehicle = self._to_vehicle, []
        return out

    def take_for_broker(self) -> list[Outgoing]:
        """Protocol messages to publish, in order (and forget them)."""
        return self.reports.take()

    def acknowledged(self, msg_id: str) -> None:
        """The broker has acknowledged report ``msg_id``: it no longer needs publishing again.

        Written to the state file by the next :meth:`tick` (one write for all the acknowledgements
        since the last), and not during an upload, whose round trips an fsync would hold up. A crash
        in between only makes a restarted bridge publish the report again, with the same id.
        """
        if self.state.unacked.pop(msg_id, None) is not None:
            self._acks_unsaved = True

    # --- the manager's side ------------------------------------------------------------------------

    def on_tasks(self, topic: str, payload: bytes, now: float) -> None:
        """A task or full plan on ``mtrr/vehicles/{v}/tasks``; durable in the state file on return.

        The work starts on the next :meth:`tick` (the runner ticks right after, with a fresh time).

        Raises:
            MessageError: a message the protocol refuses (the runner logs it and counts it).
        """
        delivery = protocol.parse_tasks(topic, payload)
        tasks = sorted(delivery.tasks, key=lambda t: t.seq) if delivery.full_plan else delivery.tasks
        if delivery.full_plan:
            for key in [k for k in self.state.queue if self.state.tasks[k].mission == delivery.mission]:
                self.state.queue.remove(key)
                self.state.tasks[key].phase = "dropped"
        changed = delivery.full_plan
        for task in tasks:
            key = task_key(task.mission_id, task.task)
            seen = self.state.tasks.get(key)
            if seen is not None and seen.phase != "dropped":
                self.counters["duplicate_tasks"] += 1
                if seen.phase in FINAL_PHASES:
                    # Right for a repeat; wrong for a new mission that reuses an old id (a manager
                    # started on fresh stores): say so, since the task will not run.
                    log.warning(
                        "%s: task %s of mission %s is already %s here (%s): ignored as a repeat",
                        self.codename,
                        task.task,
                        task.mission_id,
                        seen.phase,
                        self.config.state_file or "this run",
                    )
                continue
            self.state.tasks[key] = TaskRecord.of(task)
            self.state.queue.append(key)
            changed = True
        if changed:
            self._save()

    def on_control(self, topic: str, payload: bytes, now: float) -> None:
        """A control command on ``mtrr/vehicles/{v}/control`` (MessageError when refused); a command
        for the vehicle goes out on the next :meth:`tick`."""
        obj = protocol.decode(topic, payload)
        command = obj.get("command")
        if command in ("PAUSE", "RESUME"):
            mission = obj.get("mission")
            if not isinstance(mission, str) or not mission:
                raise MessageError(f"{topic}: field 'mission': missing")
        else:
            parsed = protocol.parse_control(topic, payload)
            command, mission = parsed.command, parsed.mission
        if command == "REPORT_STATE":
            if self.link_up:
                self._send_state(now)
            return
        cur = self._current()
        if command == "ABORT":
            for key in [k for k in self.state.queue if self.state.tasks[k].mission == mission]:
                self.state.queue.remove(key)
                self.state.tasks[key].phase = "dropped"
            self._save()
            if cur is None or cur.mission != mission:
                return
            if cur.phase in ("uploading", "starting"):
                # Not started on the vehicle yet: stopping the handshake is the whole abort.
                self.upload = None
                self.commands = deque(c for c in self.commands if c.purpose != "start")
                if self.command is not None and self.command.purpose == "start":
                    self.command = None
                self._finish(cur, "aborted", TaskStatus.ABORTED, None)
                return
            if self.config.abort_action == "rtl":
                self._command("abort", mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, ())
            else:
                self._command("abort", mavlink2.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,))
        elif cur is not None and cur.mission == mission and cur.phase == "running":
            self._command(
                command.lower(), mavlink2.MAV_CMD_DO_PAUSE_CONTINUE, (0.0 if command == "PAUSE" else 1.0,)
            )

    # --- the vehicle's side ------------------------------------------------------------------------

    def on_mavlink(self, msg: Any, now: float) -> None:
        """One MAVLink message from the link (any system; garbage included)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters["bad_data"] += 1
            return
        self.counters["messages"] += 1
        autopilot = self._of_our_system(msg, kind)
        if autopilot is None:
            return
        if kind == "HEARTBEAT":
            # Only the autopilot's heartbeat counts: a camera or a companion computer of the same
            # system has its own, and is not the vehicle.
            if autopilot and self.component_id in (None, msg.get_srcComponent()):
                self._heartbeat(msg, now)
            else:
                self.counters["other_component"] += 1
            return
        if kind in TELEMETRY_TYPES:
            self._telemetry(msg, now)
            return
        if self.link_up:
            self._on_link(msg, kind, now)

    def _of_our_system(self, msg: Any, kind: str) -> bool | None:
        """None for a message of another system (counted); else whether it is an autopilot's
        HEARTBEAT. The first autopilot heard chooses the system when the configuration did not."""
        src = msg.get_srcSystem()
        autopilot = kind == "HEARTBEAT" and msg.type not in _NOT_VEHICLES
        autopilot = autopilot and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
        if autopilot and self.system_id is None:
            self.system_id = src
        if src != self.system_id:
            self.counters["other_system"] += 1
            return None
        return bool(autopilot)

    def _telemetry(self, msg: Any, now: float) -> None:
        """Telemetry: the state kept up to date, a state vector at most ``state_rate_hz``."""
        moved = self.telemetry.update(msg)
        if moved:
            self._position_time = self.wall()
        if moved and self.link_up and self.config.state_rate_hz > 0 and now >= self._next_state:
            self._next_state = now + 1.0 / self.config.state_rate_hz
            self._send_state(now)

    def _on_link(self, msg: Any, kind: str, now: float) -> None:
        """A message of the vehicle while the link is up: the exchanges in flight, status texts,
        mission progress; then the work moves on."""
        if self.upload is not None:
            self._to_vehicle += self.upload.handle(msg, now)
        if self.command is not None:
            self._to_vehicle += self.command.handle(msg, now)
        if kind == "STATUSTEXT":
            said = self.status_texts.event(msg, now)
            if said is not None:
                self.reports.event("MAVLINK_STATUSTEXT", said[0], said[1], None)
        elif kind == "MISSION_CURRENT":
            self._mission_current(msg)
        elif kind == "MISSION_ITEM_REACHED":
            self._item_reached(int(msg.seq))
        self._advance(now)

    def tick(self, now: float) -> None:
        """Time passes: our own HEARTBEAT, heartbeat loss, protocol timeouts, the next piece of work."""
        if now >= self._next_gcs_beat:
            # A ground station announces itself once a second; autopilots (ArduPilot's GCS failsafe)
            # watch for it.
            self._next_gcs_beat = now + 1.0
            self._to_vehicle.append(
                self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            )
        if self._acks_unsaved and self.upload is None:
            self._save()
        beat = self.last_heartbeat
        if self.link_up and beat is not None and now - beat > self.config.heartbeat_timeout:
            self._link_lost()
        if not self.link_up:
            return
        cur = self._current()
        if self._confirm_start and cur is not None and now - self._linked_at > START_CHECK_SECONDS:
            self._start_confirmed(cur, None)
        if self.upload is not None:
            self._to_vehicle += self.upload.tick(now)
        if self.command is not None:
            self._to_vehicle += self.command.tick(now)
        self._advance(now)

    # --- internals: the link ---------------------------------------------------------------------

    def _heartbeat(self, msg: Any, now: float) -> None:
        self.last_heartbeat = now
        self.component_id = int(msg.get_srcComponent())
        self.autopilot = int(msg.autopilot)
        if self.kind is None:
            self.kind = kind_of_mav_type(int(msg.type))
            self.telemetry.kind = self.kind
        if not self.link_up:
            self.link_up = True
            self._linked_at = now
            self.counters["link_up"] += 1
            # Reports of a previous run the broker never acknowledged: same ids, so a copy that did
            # arrive is ignored by the manager.
            for key, (topic, payload) in self._replay.items():
                if key in self.state.unacked:
                    self.reports.queue.append(Outgoing(topic, payload, 1, key))
            self._replay = {}
            self.reports.event(
                "MAVLINK_LINK",
                "info",
                f"MAVLink system {self.system_id} ({_enum_name('MAV_TYPE', int(msg.type))}, "
                f"{_enum_name('MAV_AUTOPILOT', int(msg.autopilot))}) linked as {self.kind} "
                f"{self.codename} through {self.config.connect}",
                f"{self.codename}-{self.run_id}-link-{self.counters['link_up']}",
            )
        if msg.system_status != self.system_status:
            self.system_status = int(msg.system_status)
            self._health(self.system_status)
        self._advance(now)

    def _health(self, system_status: int) -> None:
        """A change of the autopilot's own status: a failure ends the task on the vehicle."""
        verdict = status_failure(system_status)
        if verdict is None:
            return
        severity, text = verdict
        cur = self._current()
        if severity == "critical" and cur is not None and cur.phase in ("starting", "running"):
            self._finish(cur, "failed", TaskStatus.FAILED, f"the autopilot reports a failure: {text}")
        else:
            self.reports.event("MAVLINK_FAILURE", severity, text, None)

    def _link_lost(self) -> None:
        self.link_up = False
        self.counters["link_lost"] += 1
        log.warning(
            "%s: no HEARTBEAT for %.1f s: link lost, silent", self.codename, self.config.heartbeat_timeout
        )
        cur = self._current()
        if self.upload is not None and cur is not None and cur.phase == "uploading":
            self.upload = None  # begun again from MISSION_COUNT when the link is back
        if self.command is not None:
            # Sent again from the start once the link is back.
            self.commands.appendleft(dataclasses.replace(self.command, state="idle", reason=None))
            self.command = None

    # --- internals: the work ---------------------------------------------------------------------

    def _save(self) -> None:
        """Write the state file (it holds every acknowledgement so far too)."""
        self._acks_unsaved = False
        self.state.save()

    def _current(self) -> TaskRecord | None:
        key = self.state.current
        return None if key is None else self.state.tasks.get(key)

    def _restore(self) -> None:
        """After a restart: an unfinished upload starts over (see :meth:`_advance`); a start that was
        not acknowledged is checked first: the vehicle's MISSION_CURRENT says whether the mission
        runs (then it is followed, not started again), else MAV_CMD_MISSION_START goes out again."""
        cur = self._current()
        self._confirm_start = cur is not None and cur.phase == "starting"

    def _start_confirmed(self, rec: TaskRecord, msg: Any | None) -> None:
        """Settle a start left unacknowledged by a restart, with the first MISSION_CURRENT (or None
        when none came in time)."""
        self._confirm_start = False
        running = (mavlink2.MISSION_STATE_ACTIVE, mavlink2.MISSION_STATE_PAUSED)
        if msg is not None and msg.mission_state in running and msg.total == rec.items - rec.first:
            rec.phase, rec.progress = "running", 0.0
            self.reports.status(rec, TaskStatus.RUNNING, 0.0, None)  # same id as a copy sent before
            self._save()
        else:
            self._command("start", mavlink2.MAV_CMD_MISSION_START, (float(rec.first), float(rec.items - 1)))

    def _advance(self, now: float) -> None:
        """Move the work on: a finished upload starts the task, a finished command is taken into
        account, the next command goes out, the next task is uploaded."""
        if self.upload is not None and self.upload.done:
            finished, self.upload = self.upload, None
            self._upload_done(finished)
        if self.command is not None and self.command.done:
            done, self.command = self.command, None
            self._command_done(done)
        if self.command is None and self.commands:
            self.command = self.commands.popleft()
            self._to_vehicle += self.command.start(now)
        cur = self._current()
        if cur is not None and cur.phase == "uploading" and self.upload is None:
            self._begin_upload(cur, now)
        if self._current() is None and self.state.queue:
            # Not saved here: after a crash, a task still first in the saved queue is uploaded
            # again, as one saved "uploading" would be (and the upload's time holds no fsync).
            key = self.state.queue.pop(0)
            self.state.current = key
            self.state.tasks[key].phase = "uploading"
            self._begin_upload(self.state.tasks[key], now)

    def _begin_upload(self, rec: TaskRecord, now: float) -> None:
        try:
            items = items_for_task(
                rec.to_task(),
                kind=self.kind or "USV",
                onboard_planning=self.config.onboard_planning,
                hover_seconds=self.config.hover_seconds,
                survey_spacing=self.config.survey_spacing,
            )
        except TaskRefused as exc:
            self.counters["refused"] += 1
            self._finish(rec, "failed", TaskStatus.FAILED, str(exc))
            return
        home = self.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        if home:
            items = [placeholder_home(), *items]  # ArduPilot keeps item 0 for home
        rec.items, rec.first = len(items), int(home)
        rec.seqs = [seq for seq, item in enumerate(items) if item.is_nav and seq >= rec.first]
        self.upload = MissionUpload(
            self.mav,
            self.system_id or 0,
            self.component_id or 1,
            items,
            self.config.upload_timeout,
            self.config.upload_retries,
        )
        self.counters["uploads"] += 1
        self._to_vehicle += self.upload.start(now)

    def _upload_done(self, upload: MissionUpload) -> None:
        cur = self._current()
        self.counters["resent"] += upload.resent
        if cur is None or cur.phase != "uploading":
            return
        if upload.state == "failed":
            self._finish(cur, "failed", TaskStatus.FAILED, f"mission upload refused: {upload.reason}")
            return
        if upload.elapsed is not None:
            self.upload_times.append(upload.elapsed)
        cur.phase = "starting"
        self._save()
        ms = (upload.elapsed or 0.0) * 1000
        self.reports.event(
            "MISSION_UPLOADED",
            "info",
            f"task {cur.task}: {upload.items_sent} of {len(upload.items)} mission items in {ms:.1f} ms "
            f"({upload.resent} repeated after a timeout)",
            self.reports.report_id(cur, "uploaded", 0),
        )
        self._command("start", mavlink2.MAV_CMD_MISSION_START, (float(cur.first), float(cur.items - 1)))

    def _command(self, purpose: str, command: int, params: tuple[float, ...]) -> None:
        """Queue a command for the current task (at most one of each purpose at a time)."""
        cur = self._current()
        subject = "" if cur is None else cur.key
        pending = [*self.commands, *([self.command] if self.command is not None else [])]
        if any(c.purpose == purpose and c.subject == subject for c in pending):
            return  # an ABORT repeated while the first is in flight, say: one is enough
        self.commands.append(
            CommandExchange(
                self.mav,
                self.system_id or 0,
                self.component_id or 1,
                command,
                params,
                self.config.command_timeout,
                self.config.command_retries,
                purpose,
                subject,
            )
        )

    def _command_done(self, done: CommandExchange) -> None:
        cur = self._current()
        if cur is not None and done.subject != cur.key:
            cur = None  # the answer for a task that is over: it changes nothing now
        if done.purpose == "start" and cur is not None and cur.phase == "starting":
            if done.state == "accepted":
                cur.phase = "running"
                cur.progress = 0.0
                self.reports.status(cur, TaskStatus.RUNNING, 0.0, None)
                self._save()
            else:
                self._finish(cur, "failed", TaskStatus.FAILED, f"mission start refused: {done.reason}")
        elif done.purpose == "abort" and cur is not None:
            if done.state == "accepted":
                self._finish(cur, "aborted", TaskStatus.ABORTED, None)
            else:
                self.reports.event(
                    "MAVLINK_FAILURE",
                    "critical",
                    f"ABORT of task {cur.task} not carried out: {done.reason}",
                    self.reports.report_id(cur, "abort-failed", 0),
                )
        elif done.state == "failed":
            self.reports.event("MAVLINK_FAILURE", "warning", f"{done.purpose.upper()}: {done.reason}", None)

    def _mission_current(self, msg: Any) -> None:
        cur = self._current()
        if cur is not None and cur.phase == "starting" and self._confirm_start:
            self._start_confirmed(cur, msg)
        if cur is None or cur.phase != "running" or not cur.seqs:
            return
        seq = int(msg.seq)
        # ``total`` excludes a home item kept in the mission (ArduPilot); 0 = not supported.
        total, expected = int(getattr(msg, "total", 0)), cur.items - cur.first
        if total not in (0, expected):
            held = "no mission" if total == 65535 else f"{total} items"
            reason = (
                f"the vehicle no longer holds the task's mission (MISSION_CURRENT: {held}, "
                f"{expected} uploaded)"
            )
            self._finish(cur, "failed", TaskStatus.FAILED, reason)
            return
        complete = getattr(msg, "mission_state", 0) == mavlink2.MISSION_STATE_COMPLETE
        if complete and seq >= cur.seqs[-1]:
            self._finish(cur, "completed", TaskStatus.COMPLETED, None)
            return
        passed = sum(1 for s in cur.seqs if s < seq)
        progress = float(int(100 * passed / len(cur.seqs)))
        if 0 < progress < 100 and progress > cur.progress:
            # Not saved: after a restart MISSION_CURRENT gives the progress again, and the report
            # its same id.
            cur.progress = progress
            self.reports.status(cur, TaskStatus.RUNNING, progress, None)

    def _item_reached(self, seq: int) -> None:
        cur = self._current()
        if cur is not None and cur.phase == "running" and cur.seqs and seq == cur.seqs[-1]:
            self._finish(cur, "completed", TaskStatus.COMPLETED, None)

    def _finish(self, rec: TaskRecord, phase: Phase, status: TaskStatus, reason: str | None) -> None:
        rec.phase = phase
        rec.params = {}  # a finished task is remembered by its key only: the state file stays small
        progress = 100.0 if status is TaskStatus.COMPLETED else max(rec.progress, 0.0)
        self.reports.status(rec, status, progress, reason)
        if reason is not None:
            self.reports.event(
                "MAVLINK_FAILURE", "warning", reason, self.reports.report_id(rec, "failure", 0)
            )
        if self.state.current == rec.key:
            self.state.current = None
        self._save()

    def _send_state(self, now: float) -> None:
        # The time is the position's: an answer to REPORT_STATE does not make an old fix look new.
        vector = self.telemetry.state_vector(
            self.codename, self._position_time or self.wall(), self.reports.next_id()
        )
        if vector is None:
            return
        self.counters["state_vectors"] += 1
        self.reports.state_vector(vector)
