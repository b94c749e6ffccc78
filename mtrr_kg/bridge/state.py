"""The bridge's small persistent state: which tasks it has seen, where each one is, what is unsent.

A bridge restart must neither repeat nor lose anything: a task the manager re-sends is recognised
(same mission and task id, any phase), the task in progress is followed on after the restart (its
mission items are already on the vehicle: nothing is uploaded again), and a report published but
not yet acknowledged by the broker is published again (with the same ``msg_id``, so the manager
ignores it if the first copy did arrive). :class:`BridgeState` holds this and writes it to one JSON
file, atomically (a temporary file, fsync, rename), after every change that matters.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from mtrr_kg.errors import ConfigError
from mtrr_kg.model import Task

Phase = Literal["queued", "uploading", "starting", "running", "completed", "failed", "aborted", "dropped"]
FINAL_PHASES = frozenset({"completed", "failed", "aborted", "dropped"})
VERSION = 1
#: Finished tasks remembered for recognising repeats (by key, about 200 bytes each in the file);
#: the oldest are forgotten beyond this.
MAX_REMEMBERED = 5_000


def task_key(mission: str, task: str) -> str:
    return json.dumps([mission, task], ensure_ascii=False)


@dataclass
class TaskRecord:
    """One task as the bridge knows it. ``seqs`` are the mission seq numbers of its NAV items."""

    mission: str
    task: str
    type: str
    level: str
    seq: int
    params: dict[str, Any]
    phase: Phase = "queued"
    seqs: list[int] = field(default_factory=list)
    items: int = 0
    first: int = 0  # the first item MAV_CMD_MISSION_START starts from (1 on ArduPilot: 0 is home)
    progress: float = -1.0  # the last RUNNING progress reported

    @property
    def key(self) -> str:
        return task_key(self.mission, self.task)

    @classmethod
    def of(cls, task: Task) -> TaskRecord:
        return cls(task.mission_id, task.task, task.type, task.level, task.seq, dict(task.params))

    def to_task(self) -> Task:
        level: Any = self.level
        return Task(self.mission, self.task, self.type, level, self.seq, dict(self.params))


@dataclass
class BridgeState:
    """Tasks seen (by key), the queue to upload, the task on the vehicle, and unacknowledged reports."""

    path: Path | None = None
    tasks: dict[str, TaskRecord] = field(default_factory=dict)
    queue: list[str] = field(default_factory=list)
    current: str | None = None
    #: msg_id → (topic, payload) of reports published and not yet acknowledged by the broker.
    unacked: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict)

    @classmethod
    def load(cls, path: Path | None) -> BridgeState:
        """The state saved at ``path`` (a fresh one when the file does not exist)."""
        if path is None or not path.exists():
            return cls(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if data.get("version") != VERSION:
                raise ValueError(f"version {data.get('version')!r}, expected {VERSION}")
            tasks = {}
            for raw in data["tasks"]:
                rec = TaskRecord(**raw)
                tasks[rec.key] = rec
            state = cls(
                path,
                tasks,
                [str(k) for k in data["queue"]],
                data["current"],
                {str(k): (str(v[0]), dict(v[1])) for k, v in data["unacked"].items()},
            )
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(
                f"{path}: not a bridge state file ({exc}); move it away to start the bridge afresh"
            ) from None
        for key in [*state.queue, *([state.current] if state.current else [])]:
            if key not in state.tasks:
                raise ConfigError(f"{path}: queue names task {key} that the file does not hold")
        return state

    def save(self) -> None:
        """Write the state atomically (no-op without a path)."""
        if self.path is None:
            return
        self._forget_oldest()
        data: Mapping[str, Any] = {
            "version": VERSION,
            "tasks": [asdict(r) for r in self.tasks.values()],
            "queue": self.queue,
            "current": self.current,
            "unacked": {k: [t, p] for k, (t, p) in self.unacked.items()},
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", encoding="utf-8") as f:
            json.dump(data, f, ensure_ascii=False, separators=(",", ":"))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def _forget_oldest(self) -> None:
        final = [k for k, r in self.tasks.items() if r.phase in FINAL_PHASES]
        for key in final[: max(0, len(final) - MAX_REMEMBERED)]:
            del self.tasks[key]
