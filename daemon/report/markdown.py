"""report.md: the ``Report`` as markdown, and ``write_report`` (markdown, PNGs, JSON)."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from fare_patrol.daemon.report.analyse import CoverageArrays, Report
from fare_patrol.daemon.report.extract import LogData
from fare_patrol.planner.figures import format_duration

MISSING = "–"
"""What a table shows for a figure that does not exist."""


def _duration(value_s: float | None) -> str:
    return format_duration(value_s, missing=MISSING)


def _pct(value: float | None) -> str:
    return MISSING if value is None else f"{100.0 * value:.1f} %"


def _table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return lines


class _Times:
    """Times of a report relative to the start of its run."""

    def __init__(self, report: Report) -> None:
        self.t0 = report.start_s

    def __call__(self, stamp_s: float) -> str:
        return _duration(stamp_s - self.t0)


def _section(title: str, table: list[str], empty: str = "None.") -> list[str]:
    return ["", f"## {title}", "", *(table or [empty])]


def _summary(report: Report) -> list[str]:
    span = report.end_s - report.start_s
    out = [
        f"# Patrol report: {', '.join(report.robot_ids) or 'unknown robot'}",
        "",
        f"- Run: {_duration(span)} of sim time ({report.messages} messages read)",
        f"- Loops completed: **{len(report.loops)}**",
        f"- Coverage seen over the whole run: {_pct(report.coverage_total)} of "
        f"{report.floor_cells} floor cells ({report.cells_never_seen} never seen)",
        f"- Worst time a floor cell went unseen: {_duration(report.worst_cell_idleness_s)}",
        f"- Goals failed/skipped: {len(report.problems)}; alerts: {len(report.alerts)}; "
        f"replans: {len(report.replans)}; pose gaps: {len(report.pose_gaps)}; "
        f"stalls: {len(report.stalls)}",
        "",
        "Times below are from the start of the run (sim time). Pictures: "
        "[trajectory](trajectory.png), [idleness](idleness.png), [timeline](timeline.png).",
    ]
    files = [f"- {f['summary']}" for f in report.files]
    if report.salvaged:
        files += [
            "",
            f"**Salvaged log:** {report.lost_bytes} bytes could not be read "
            f"(~{_duration(report.lost_span_s)} of patrol lost at the end of the cut file(s)).",
        ]
    return out + _section("Files", files)


def _plans(report: Report) -> list[str]:
    rows = (
        (
            p["plan_id"],
            p["waypoints"],
            _duration(p["revisit_time_s"]),
            _pct(p["coverage"]),
            f"{p['fov_deg']:.0f}° / {p['range_m']:.1f} m",
        )
        for p in report.plans
    )
    header = ["plan", "waypoints", "planned revisit", "planned coverage", "sensor"]
    return _section("Plans", _table(header, rows))


def _loops(report: Report, rel: _Times, limit: int) -> list[str]:
    if not report.loops:
        return _section("Loops: measured vs planned revisit time", [], "No loop was completed.")
    rows = (
        (
            loop.loop,
            loop.plan_id,
            rel(loop.start_s),
            _duration(loop.measured_s),
            _duration(loop.planned_s),
            f"{loop.measured_s / loop.planned_s:.2f}" if loop.planned_s > 0 else MISSING,
            _pct(loop.coverage),
            _pct(loop.planned_coverage),
        )
        for loop in report.loops[:limit]
    )
    header = ["loop", "plan", "start", "measured", "planned", "ratio", "coverage", "planned cov."]
    return _section("Loops: measured vs planned revisit time", _table(header, rows))


def _zones(report: Report) -> list[str]:
    """The per-zone table of a zoned plan (nothing for a plain one)."""
    if not report.zones:
        return []
    rows = (
        (
            z.name,
            _duration(z.deadline_s),
            _duration(z.planned_worst_s or None),
            _duration(z.worst_s),
            _duration(z.max_s),
            _duration(z.mean_s),
            f"{z.places} ({z.never_seen} never seen)",
            z.unplanned,
            z.overdue_alerts,
            _duration(z.overdue_s) if z.overdue_alerts else MISSING,
            MISSING if z.met is None else ("yes" if z.met else "**no**"),
        )
        for z in report.zones
    )
    header = [
        "zone",
        "deadline",
        "planned worst",
        "worst (p95)",
        "max",
        "mean",
        "places",
        "not planned",
        "overdue alerts",
        "time overdue",
        "deadline met",
    ]
    text = (
        f"Plan {report.zones[0].plan_id}. Per zone, over its places (its floor cells that the "
        "plan's waypoints see, as the daemon counts them): the longest time each place went "
        "unseen (as on the idleness map, where the zones are drawn), its 95th percentile over "
        "the places (robust to the few places at the exact edge of a planned view), the "
        "maximum and the mean; the planner's worst revisit; the daemon's `zone_overdue` "
        "alerts. *Not planned*: floor cells of the zone that no waypoint sees (glimpsed at "
        "most on the way; not kept to the deadline)."
    )
    return _section("Zones: idleness per zone", [text, "", *_table(header, rows)])


def _waypoints(report: Report, rel: _Times) -> list[str]:
    header = [
        "plan",
        "waypoint",
        "visits",
        "average",
        "worst",
        "worst ended at",
        "mean revisit",
        "worst arrival",
        "planned leg",
    ]
    rows = (
        (
            w.plan_id,
            w.index,
            w.visits,
            _duration(w.average_idleness_s),
            _duration(w.worst_idleness_s),
            rel(w.worst_until_s),
            _duration(w.mean_revisit_s),
            _duration(w.worst_arrival_s),
            _duration(w.planned_arrival_s),
        )
        for w in report.waypoints
    )
    return _section("Waypoint idleness", _table(header, rows))


def _problems(report: Report, rel: _Times, limit: int) -> list[str]:
    rows = (
        (rel(p.stamp_s), p.waypoint, p.kind, p.attempt, p.reason) for p in report.problems[:limit]
    )
    header = ["time", "waypoint", "what", "attempt", "reason"]
    return _section("Goals failed or skipped", _table(header, rows) if report.problems else [])


def _alerts(report: Report, rel: _Times, limit: int) -> list[str]:
    rows = (
        (
            rel(a.raised_s),
            rel(a.cleared_s) if a.cleared_s is not None else "still active",
            a.kind,
            MISSING if a.waypoint is None else a.waypoint,
            a.message,
        )
        for a in report.alerts[:limit]
    )
    header = ["raised", "cleared", "kind", "waypoint", "message"]
    return _section("Alerts", _table(header, rows) if report.alerts else [])


def _replans(report: Report, rel: _Times) -> list[str]:
    rows = (
        (rel(r["stamp_s"]), r["old_plan_id"], r["plan_id"], r["start_index"])
        for r in report.replans
    )
    header = ["time", "from", "to", "start waypoint"]
    return _section("Replans", _table(header, rows) if report.replans else [])


def _stalls(report: Report, rel: _Times, limit: int) -> list[str]:
    rows = ((rel(s.start_s), _duration(s.duration_s), s.waypoint) for s in report.stalls[:limit])
    header = ["start", "duration", "heading to waypoint"]
    title = "Stalls (robot still with a goal outstanding)"
    return _section(title, _table(header, rows) if report.stalls else [])


def _pose_gaps(report: Report, rel: _Times, limit: int) -> list[str]:
    longest = sorted(report.pose_gaps, key=lambda g: -g.duration_s)[:limit]
    rows = ((rel(g.start_s), _duration(g.duration_s)) for g in longest)
    title = f"Gaps in the pose stream (nominal period {report.pose_period_s * 1000:.0f} ms)"
    return _section(title, _table(["start", "gap"], rows) if longest else [])


def markdown(report: Report, *, limit: int = 50) -> str:
    """report.md text, a function per section (long tables are cut at ``limit`` rows; the
    JSON has them all)."""
    rel = _Times(report)
    out = [
        *_summary(report),
        *_plans(report),
        *_loops(report, rel, limit),
        *_zones(report),
        *_waypoints(report, rel),
        *_problems(report, rel, limit),
        *_alerts(report, rel, limit),
        *_replans(report, rel),
        *_stalls(report, rel, limit),
        *_pose_gaps(report, rel, limit),
    ]
    if report.notes:
        out += _section("Notes", [f"- {note}" for note in report.notes])
    return "\n".join(out) + "\n"


def write_report(
    report: Report,
    data: LogData,
    arrays: CoverageArrays,
    out_dir: Path,
    *,
    write_json: bool = False,
) -> list[Path]:
    """Write report.md, the PNGs and (``write_json``) report.json into ``out_dir``."""
    from fare_patrol.daemon.report import pictures

    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "report.md"]
    written[0].write_text(markdown(report), encoding="utf-8")
    written += pictures.write_pictures(report, data, arrays, out_dir)
    if write_json:
        path = out_dir / "report.json"
        path.write_text(json.dumps(report.to_json(), indent=1, allow_nan=False, default=str))
        written.append(path)
    return written
