"""The SWARMs final trial as the paper published it: Tables 3-8 (benchmarks/data/paper/), read as
the missions a replay runs, and the paper's sub-activity columns matched to ours."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

#: The trial's Tables 3-8 as CSV, transcribed from the paper (benchmarks/data/paper/README.md).
PAPER = Path(__file__).resolve().parent / "data" / "paper"

# Our sub-activity → the paper's column and label, per activity.
START_COLS = [
    ("validate", "t_logplan", "Log plan (ours: validate)"),
    ("store_coordinates", "t_storecoords", "Store coordinates"),
    ("store_plan", "t_storeplan", "Store plan"),
    ("store_vehicles", "t_storeveh", "Store vehicles"),
    ("parse_vehicles", "t_parseveh", "Parse vehicles"),
    ("subscribe", "t_subsevents", "Subscribe to events"),
    ("publish_first", "t_pubaction", "Publish first actions"),
    ("other", "t_other", "Other"),
]
TASK_COLS = [
    ("vehicle_info", "t_veh", "Getting vehicle info"),
    ("store_status", "t_stostat", "Storing task status in database"),
    ("notify", "t_sendstat", "Sending task status to MMT"),
    ("next_action", "t_sendact", "Assigning next action"),
    ("other", "t_other", "Other activities"),
]


@dataclass
class MissionRow:
    mission: int
    high: int
    low: int
    vehicles: list[str]
    n_status: int
    n_next: int
    n_sv: int
    n_sal: int

    @property
    def actions(self) -> int:
        return self.high + self.low


def paper_csv(name: str) -> list[dict[str, str]]:
    with (PAPER / name).open(newline="") as f:
        return list(csv.DictReader(f))


def load_missions() -> list[MissionRow]:
    t5 = {r["mission"]: r for r in paper_csv("table5_task_reports_ms.csv")}
    t7 = {r["mission"]: r for r in paper_csv("table7_state_vectors_ms.csv")}
    out = []
    for r in paper_csv("table3_missions.csv"):
        k = r["mission"]

        def num(table: dict[str, dict[str, str]], col: str, k: str = k) -> int:
            return int(table[k][col] or 0)

        out.append(
            MissionRow(
                int(k),
                int(r["high_level_actions"]),
                int(r["low_level_actions"]),
                r["vehicles"].split(";"),
                num(t5, "n_reports"),
                num(t5, "n_actions"),
                num(t7, "n_reports"),
                num(t7, "n_reports_salinity"),
            )
        )
    return out


def scaled(row: MissionRow, fraction: float) -> MissionRow:
    """The mission with ``fraction`` of its reports (at least one of each kind it has); the
    next-action assignments are kept whole (capped by the status reports left)."""
    if fraction >= 1.0:
        return row

    def part(n: int) -> int:
        return max(1, round(n * fraction)) if n else 0

    n_status = max(part(row.n_status), row.n_next)
    return MissionRow(
        row.mission, row.high, row.low, row.vehicles, n_status, row.n_next, part(row.n_sv), part(row.n_sal)
    )
