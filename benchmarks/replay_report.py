"""The replay's report: what each mission cost (:class:`MissionTimes`, :class:`ReplayRun`), printed
beside the paper's Tables 4, 6 and 8, with Pareto and scatter plots (``benchmarks/results/replay.md``)."""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.paper import START_COLS, TASK_COLS, MissionRow, paper_csv


@dataclass
class MissionTimes:
    """What one mission cost, from history timings (ours) plus the writer's graph time."""

    mission: int
    actions: int
    start: dict[str, float] = field(default_factory=dict)  # sub → ms
    task: dict[str, float] = field(default_factory=dict)  # sub → total ms
    n_task: int = 0
    env: dict[str, float] = field(default_factory=dict)
    n_env: int = 0
    graph_sv_ms: float = 0.0  # writer time on batches following a state vector
    graph_status_ms: float = 0.0
    next_sent: int = 0


@dataclass
class ReplayRun:
    name: str
    missions: list[MissionTimes]
    wall_s: float
    payloads: list[tuple[int, str, dict[str, Any]]]  # (mission, kind, payload) in order


# ---------------------------------------------------------------------------- summaries
def _f(x: float) -> str:
    return f"{x:,.2f}"


def start_table(run: ReplayRun, paper: list[dict[str, str]]) -> tuple[list[str], list[float], list[float]]:
    """Table 4 side by side: average ms per mission start and Pareto share, paper vs ours."""
    ids = {m.mission for m in run.missions}
    prow = [r for r in paper if int(r["mission"]) in ids]
    p_avg = [statistics.fmean(float(r[col]) for r in prow) for _, col, _ in START_COLS]
    o_avg = [statistics.fmean(m.start.get(sub, 0.0) for m in run.missions) for sub, _, _ in START_COLS]
    lines = _side_by_side([lab for _, _, lab in START_COLS], p_avg, o_avg, "ms per start")
    return lines, p_avg, o_avg


def task_table(run: ReplayRun) -> tuple[list[str], list[float], list[float]]:
    """Table 6 side by side: average ms per task report (the mean of per-mission averages)."""
    t6 = paper_csv("table6_task_report_avg.csv")
    p_avg = [float(r["avg_ms"]) for r in t6[: len(TASK_COLS)]]
    ms = [m for m in run.missions if m.n_task]
    o_avg = [statistics.fmean(m.task.get(sub, 0.0) / m.n_task for m in ms) for sub, _, _ in TASK_COLS]
    return _side_by_side([lab for _, _, lab in TASK_COLS], p_avg, o_avg, "ms per report"), p_avg, o_avg


def sv_table(run: ReplayRun) -> tuple[list[str], list[float], list[float], dict[str, float]]:
    """Table 8 side by side, pooled per state vector (salinity: per vector that has it)."""
    t8 = paper_csv("table8_state_vector_avg.csv")
    p_avg = [float(r["avg_ms"]) for r in t8[:4]]
    n = sum(m.n_env for m in run.missions)
    db = sum(m.env.get("history", 0.0) for m in run.missions) / n
    graph = sum(m.graph_sv_ms for m in run.missions) / n
    sal = sum(m.env.get("salinity", 0.0) for m in run.missions) / n
    other = sum(m.env.get("other", 0.0) + m.env.get("graph", 0.0) for m in run.missions) / n
    o_avg = [db, graph, sal, other]
    labels = [
        "Storing vector in the database (ours: history commit)",
        "Storing vector in the ontology (ours: graph writer, async)",
        "Storing salinity in the ontology (ours: same node, nothing extra)",
        "Other activities",
    ]
    return _side_by_side(labels, p_avg, o_avg, "ms per vector"), p_avg, o_avg, {"db": db, "graph": graph}


def _side_by_side(labels: list[str], paper: list[float], ours: list[float], unit: str) -> list[str]:
    pt, ot = sum(paper), sum(ours)
    lines = [
        f"| activity | paper {unit} | paper share | ours {unit} | ours share |",
        "|---|---:|---:|---:|---:|",
    ]
    for lab, p, o in zip(labels, paper, ours, strict=True):
        lines.append(
            f"| {lab} | {_f(p)} | {100 * p / pt:.1f} % | {o:,.3f} | {100 * o / ot if ot else 0:.1f} % |"
        )
    lines.append(f"| **total** | **{_f(pt)}** | 100 % | **{ot:,.3f}** | 100 % |")
    return lines


def spearman(run: ReplayRun) -> tuple[float, float]:
    from scipy.stats import spearmanr

    x = [m.actions for m in run.missions]
    y = [sum(m.start.values()) for m in run.missions]
    if len(set(x)) < 2:
        return float("nan"), float("nan")
    res = spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


# ---------------------------------------------------------------------------- plots
def pareto_plot(
    path: Path, title: str, labels: list[str], paper: list[float], ours: dict[str, list[float]]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("paper (SWARMs seed)", paper), *ours.items()]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.8))
    for ax, (name, values) in zip(axes, panels, strict=True):
        order = sorted(range(len(values)), key=lambda i: -values[i])
        vals = [values[i] for i in order]
        total = sum(vals) or 1.0
        short = [labels[i].split(" (")[0] for i in order]
        ax.bar(range(len(vals)), vals, color="tab:blue")
        ax.set_xticks(range(len(vals)), short, rotation=40, ha="right", fontsize=7)
        ax.set_ylabel("ms (average)")
        ax.set_title(f"{name}\ntotal {total:.2f} ms", fontsize=9)
        ax2 = ax.twinx()
        cum, acc = [], 0.0
        for v in vals:
            acc += v
            cum.append(100 * acc / total)
        ax2.plot(range(len(vals)), cum, color="tab:red", marker="o")
        ax2.set_ylim(0, 105)
        ax2.set_ylabel("cumulative %")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def scatter_plot(
    path: Path, paper: list[tuple[int, float]], runs: dict[str, list[tuple[int, float]]]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    a1.scatter([x for x, _ in paper], [y for _, y in paper], color="tab:gray")
    a1.set_title("paper: start time vs plan length (Figure 27)")
    for name, pts in runs.items():
        a2.scatter([x for x, _ in pts], [y for _, y in pts], label=name)
    a2.set_title("ours: start time vs plan length")
    a2.legend()
    for a in (a1, a2):
        a.set_xlabel("actions in the plan")
        a.set_ylabel("mission start (ms)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(
    runs: list[ReplayRun], seed: Any, rows: list[MissionRow], out: Path, *, quick: bool, plots: bool = True
) -> str:
    ids = {r.mission for r in rows}
    t4 = [r for r in paper_csv("table4_start_mission_ms.csv") if int(r["mission"]) in ids]
    lines: list[str] = []
    say = lines.append
    kind = "partial" if quick else "all missions"
    say(f"# Paper replay ({kind}, {len(rows)} missions, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC)")
    say("")
    n_status = sum(r.n_status for r in rows)
    n_sv = sum(r.n_sv for r in rows)
    n_sal = sum(r.n_sal for r in rows)
    say(
        f"{len(rows)} missions of Table 3; {n_status:,} task status reports, {n_sv:,} state "
        f"vectors of which {n_sal:,} with salinity (Tables 5 and 7, each mission's counts scaled by the "
        f"`--fraction` given; next-action assignments kept whole). Ours: history SQLite "
        "(WAL, synchronous=FULL), "
        "one commit per report; graph writer pumped after every report. Times are the manager's own "
        "sub-activity timings (history `timings`, `report.timing_report`) and the writer's `stats`."
    )
    say("")
    say("Wall time per run: " + ", ".join(f"{r.name} {r.wall_s:.1f} s" for r in runs) + ".")
    say("")
    main_run = runs[0]
    sent = sum(m.next_sent for m in main_run.missions)
    say(f"Next tasks published on COMPLETED reports: {sent} (Table 5 implies {sum(r.n_next for r in rows)}).")
    say("")
    labels_s = [lab for _, _, lab in START_COLS]
    labels_t = [lab for _, _, lab in TASK_COLS]
    ours_s: dict[str, list[float]] = {}
    ours_t: dict[str, list[float]] = {}
    ours_v: dict[str, list[float]] = {}
    for run in runs:
        say(f"## {run.name} graph")
        say("")
        say("### Mission start (Table 4; average per mission)")
        say("")
        ls, p_s, o_s = start_table(run, t4)
        lines.extend(ls)
        ours_s[f"ours, {run.name}"] = o_s
        rho, p = spearman(run)
        say("")
        say(f"Start time against plan length: Spearman ρ = {rho:.2f} (p = {p:.1g}); paper ρ = 0.79.")
        say("")
        say("### Task status reports (Table 6; mean of per-mission averages per report)")
        say("")
        lt, p_t, o_t = task_table(run)
        lines.extend(lt)
        ours_t[f"ours, {run.name}"] = o_t
        say("")
        say("### State vectors (Table 8; pooled per vector)")
        say("")
        lv, p_v, o_v, st = sv_table(run)
        lines.extend(lv)
        ours_v[f"ours, {run.name}"] = o_v
        say("")
        ratio = 100 * st["db"] / st["graph"] if st["graph"] else float("nan")
        say(
            f"Relational vs graph storage per vector: history commit {st['db']:.3f} ms, graph writer "
            f"{st['graph']:.3f} ms: relational = **{ratio:.1f} %** of the graph's time (paper: 18.50 %, "
            "9.36 ms MySQL vs 50.61 ms Fuseki). The graph write is off the report's path (asynchronous); "
            "the report's own path is the first and last rows."
        )
        say("")
    if seed is not None:
        say("## The seed's architecture rebuilt (same reports, same server)")
        say("")
        n = max(seed.vectors, 1)
        say("| per report | SQLite INSERT + commit | SPARQL UPDATE to the server | relational / ontology |")
        say("|---|---:|---:|---:|")
        say(
            f"| state vector ({seed.vectors:,}) | {seed.sv_db_ms / n:.3f} ms | "
            f"{seed.sv_graph_ms / n:.3f} ms | "
            f"{100 * seed.sv_db_ms / seed.sv_graph_ms:.1f} % |"
        )
        if seed.salinity:
            say(
                f"| salinity, second UPDATE ({seed.salinity:,}) | – | "
                f"{seed.salinity_ms / seed.salinity:.3f} ms | – |"
            )
        m = max(seed.statuses, 1)
        say(
            f"| task status ({seed.statuses:,}) | {seed.status_db_ms / m:.3f} ms | "
            f"{seed.status_graph_ms / m:.3f} ms | "
            f"{100 * seed.status_db_ms / seed.status_graph_ms:.1f} % |"
        )
        say("")
        if len(runs) > 1:
            srv = runs[1]
            nv = sum(x.n_env for x in srv.missions)
            ours_path = sum(x.env.get("history", 0) + x.env.get("other", 0) for x in srv.missions) / nv
            seed_path = (seed.sv_db_ms + seed.sv_graph_ms + seed.salinity_ms) / n
            say(
                f"A state vector's synchronous path on the same server: seed {seed_path:.3f} ms "
                f"(commit + UPDATE + salinity UPDATE) vs ours {ours_path:.3f} ms (history commit; the "
                "graph follows in batches): "
                f"**{seed_path / ours_path:.1f}×**."
            )
            say("")
    if not plots:
        return "\n".join(lines) + "\n"
    pareto_plot(
        out / "replay_start_pareto.png",
        "Mission start: sub-activities (Table 4, Figs. 29–30)",
        labels_s,
        p_s,
        ours_s,
    )
    pareto_plot(
        out / "replay_task_pareto.png",
        "Task status report: sub-activities (Table 6, Figs. 31–33)",
        labels_t,
        p_t,
        ours_t,
    )
    labels_v = ["Store vector in database", "Store vector in ontology", "Store salinity", "Other"]
    pareto_plot(
        out / "replay_state_pareto.png",
        "State vector: sub-activities (Table 8, Figs. 34–35)",
        labels_v,
        p_v,
        ours_v,
    )
    paper_pts = []
    t3 = {int(r["mission"]): int(r["total_actions"]) for r in paper_csv("table3_missions.csv")}
    for r in t4:
        paper_pts.append((t3[int(r["mission"])], sum(float(v) for k, v in r.items() if k != "mission")))
    scatter_plot(
        out / "replay_start_vs_actions.png",
        paper_pts,
        {run.name: [(m.actions, sum(m.start.values())) for m in run.missions] for run in runs},
    )
    say("Plots: `replay_start_pareto.png`, `replay_task_pareto.png`, `replay_state_pareto.png`, "
        "`replay_start_vs_actions.png`.")  # fmt: skip
    return "\n".join(lines) + "\n"
