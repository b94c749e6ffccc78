"""The MTRR activities on the knowledge graph: start, task report, environment report, event report,
abort — plus pause/resume, several missions at once, and resuming after a restart.

The manager lives in :mod:`mtrr_kg.mission` (one room per activity, over one state object and a
bundle of ports, behind the small front class :class:`~mtrr_kg.mission.front.MissionManager`);
this module keeps the names everyone imports.

Ordering and durability (see docs/operations.md):

- a report is committed to history (the journal of record) before anything reacts to it; the graph is
  fed from history by the batched writer, so a crash between the two loses nothing;
- the next task is published after the COMPLETED report that releases it is committed, and its
  dispatch is recorded right after publishing; on restart, a current task without a dispatch record
  is (re)sent, so no task is skipped (the window for a double send is between publish and record);
- duplicated reports (same ``msg_id``) change nothing; stale ones (for a task that is not current) are
  recorded, marked not accepted, and dispatch nothing.
"""

from __future__ import annotations

from mtrr_kg.mission.front import MissionManager
from mtrr_kg.mission.start import StartResult
from mtrr_kg.mission.state import ADAPTATION_POLICIES, Adaptation, MissionRuntime, Mode, Proposal

__all__ = [
    "ADAPTATION_POLICIES",
    "Adaptation",
    "MissionManager",
    "MissionRuntime",
    "Mode",
    "Proposal",
    "StartResult",
]
