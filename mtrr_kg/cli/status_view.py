"""How ``mtrr mission status`` (and the other mission commands) print a mission summary as text."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["mission_lines"]


def mission_lines(m: Mapping[str, Any]) -> list[str]:
    """The lines for one mission summary (:func:`mtrr_kg.mission_status.mission_status`): its state,
    one line per vehicle, its outcome once over, then what is open — proposals for reassignment,
    tasks waiting on a dependency, inferred events not cleared (sections absent when empty)."""
    ended = f", ended {m['ended']} (before this manager started)" if m.get("recorded") else ""
    lines = [f"mission {m['mission']}: {m['state']} ({m['mode']} mode){ended}"]
    for codename, v in sorted(m["vehicles"].items()):
        line = f"  {codename:<10} {v['level']:<4} {v['plan']:<9} {v['done']}/{v['tasks']} done"
        if v.get("current"):
            line += f", current {v['current']}"
            if v.get("current_label"):
                line += f" ({v['current_label']})"
        if v.get("outcome"):
            line += f", outcome {v['outcome']}"
        lines.append(line)
    if m.get("outcome"):
        lines.append(f"  outcome: {m['outcome']}")
    for p in m.get("proposals", []):
        lost = " (lost contact, plan still running)" if p.get("lost") else ""
        lines.append(f"  proposed for reassignment: the work of {p['vehicle']}{lost}: {p['reason']}")
        lines.append(f"    actions: {', '.join(p['actions'])}")
        lines.append(f"    accept: {p['accept']}   decline: {p['decline']}")
    for w in m.get("waiting", []):
        lines.append(f"  waiting: {w['task']} ({w['vehicle']}) for {', '.join(w['depends_on'])}")
    for e in m.get("events", []):
        head = f"  open event: {e['class']} ({e['severity']}) {e['vehicle']} since {e['since']}"
        lines.append(f"{head}: {e['description']}")
    return lines
