"""A driver for the slow-input tests (tests/test_slow_inputs.py): one entry point of the manager run
on one input in a process of its own, so its wall time and peak memory can be measured alone.

    python -m tests.entry_points start PLAN.ttl [FOLDER]
    python -m tests.entry_points edit ACTIONS.ttl [FOLDER]

``start`` starts the plan (with examples/fleet.ttl) on a fresh manager (in-memory graph, SQLite
history, in-process bus) and prints the result as JSON; ``edit`` starts fig4 and inserts ACTIONS into
NTNU's plan. Limits are the manager's defaults of ``mtrr serve`` (``Limits()``, no rate limit).
Exit 0 when the call returned (accepted or refused: the JSON says), 1 on an exception (printed).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from mtrr_kg.errors import MtrrError
from mtrr_kg.limits import Limits
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport import InProcessBus
from tests.conftest import EXAMPLES


def run(entry: str, source: Path, folder: Path) -> dict[str, object]:
    graph = open_graph_store("memory:")
    with History(f"sqlite:///{folder / 'history.sqlite'}") as history:
        manager = MissionManager(graph, history, InProcessBus())
        manager.set_limits(Limits(max_report_rate=0))
        manager.load_fleet(read_rdf(EXAMPLES / "fleet.ttl"))
        if entry == "start":
            result = manager.start_mission(source.read_text())
            return {"accepted": result.accepted, "reasons": list(result.reasons)[:3]}
        started = manager.start_mission((EXAMPLES / "plan-fig4.ttl").read_text())
        assert started.accepted, started.reasons
        try:
            detail = manager.edit_plan("fig4", "NTNU", "insert", actions=source.read_text())
        except MtrrError as exc:
            return {"accepted": False, "reasons": [str(exc).splitlines()[0]]}
        return {"accepted": True, "number": detail["number"]}


def main(argv: list[str]) -> int:
    entry, source = argv[0], Path(argv[1])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(argv[2]) if len(argv) > 2 else Path(tmp)
        print(json.dumps(run(entry, source, folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
