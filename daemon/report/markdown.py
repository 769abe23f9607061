"""report.md: the ``Report`` as markdown, and ``write_report`` (markdown, PNGs, JSON)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from fare_patrol.daemon.report.analyse import CoverageArrays, Report
from fare_patrol.daemon.report.extract import LogData


def _fmt_s(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    if abs(value) >= 3600:
        return f"{value / 3600:.2f} h"
    if abs(value) >= 120:
        return f"{value / 60:.1f} min"
    return f"{value:.1f} s"


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100.0 * value:.1f} %"


def _table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return lines


def markdown(report: Report, *, limit: int = 50) -> str:
    """report.md text (long tables are cut at ``limit`` rows, the JSON has them all)."""
    t0 = report.start_s

    def rel(stamp_s: float) -> str:
        return _fmt_s(stamp_s - t0)

    out = [f"# Patrol report: {', '.join(report.robot_ids) or 'unknown robot'}", ""]
    span = report.end_s - report.start_s
    out += [
        f"- Run: {_fmt_s(span)} of sim time ({report.messages} messages read)",
        f"- Loops completed: **{len(report.loops)}**",
        f"- Coverage seen over the whole run: {_pct(report.coverage_total)} of "
        f"{report.floor_cells} floor cells ({report.cells_never_seen} never seen)",
        f"- Worst time a floor cell went unseen: {_fmt_s(report.worst_cell_idleness_s)}",
        f"- Goals failed/skipped: {len(report.problems)}; alerts: {len(report.alerts)}; "
        f"replans: {len(report.replans)}; pose gaps: {len(report.pose_gaps)}; "
        f"stalls: {len(report.stalls)}",
        "",
        "Times below are from the start of the run (sim time). Pictures: "
        "[trajectory](trajectory.png), [idleness](idleness.png), [timeline](timeline.png).",
        "",
        "## Files",
        "",
    ]
    out += [f"- {f['summary']}" for f in report.files]
    if report.salvaged:
        out += [
            "",
            f"**Salvaged log:** {report.lost_bytes} bytes could not be read "
            f"(~{_fmt_s(report.lost_span_s)} of patrol lost at the end of the cut file(s)).",
        ]
    out += ["", "## Plans", ""]
    out += _table(
        ["plan", "waypoints", "planned revisit", "planned coverage", "sensor"],
        (
            (
                p["plan_id"],
                p["waypoints"],
                _fmt_s(p["revisit_time_s"]),
                _pct(p["coverage"]),
                f"{p['fov_deg']:.0f}° / {p['range_m']:.1f} m",
            )
            for p in report.plans
        ),
    )
    out += ["", "## Loops: measured vs planned revisit time", ""]
    if report.loops:
        out += _table(
            ["loop", "plan", "start", "measured", "planned", "ratio", "coverage", "planned cov."],
            (
                (
                    loop.loop,
                    loop.plan_id,
                    rel(loop.start_s),
                    _fmt_s(loop.measured_s),
                    _fmt_s(loop.planned_s),
                    f"{loop.measured_s / loop.planned_s:.2f}" if loop.planned_s > 0 else "–",
                    _pct(loop.coverage),
                    _pct(loop.planned_coverage),
                )
                for loop in report.loops[:limit]
            ),
        )
    else:
        out.append("No loop was completed.")
    out += ["", "## Waypoint idleness", ""]
    out += _table(
        [
            "plan",
            "waypoint",
            "visits",
            "average",
            "worst",
            "worst ended at",
            "mean revisit",
            "worst arrival",
            "planned leg",
        ],
        (
            (
                w.plan_id,
                w.index,
                w.visits,
                _fmt_s(w.average_idleness_s),
                _fmt_s(w.worst_idleness_s),
                rel(w.worst_until_s),
                _fmt_s(w.mean_revisit_s),
                _fmt_s(w.worst_arrival_s),
                _fmt_s(w.planned_arrival_s),
            )
            for w in report.waypoints
        ),
    )
    out += ["", "## Goals failed or skipped", ""]
    if report.problems:
        out += _table(
            ["time", "waypoint", "what", "attempt", "reason"],
            (
                (rel(p.stamp_s), p.waypoint, p.kind, p.attempt, p.reason)
                for p in report.problems[:limit]
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Alerts", ""]
    if report.alerts:
        out += _table(
            ["raised", "cleared", "kind", "waypoint", "message"],
            (
                (
                    rel(a.raised_s),
                    rel(a.cleared_s) if a.cleared_s is not None else "still active",
                    a.kind,
                    "–" if a.waypoint is None else a.waypoint,
                    a.message,
                )
                for a in report.alerts[:limit]
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Replans", ""]
    if report.replans:
        out += _table(
            ["time", "from", "to", "start waypoint"],
            (
                (rel(r["stamp_s"]), r["old_plan_id"], r["plan_id"], r["start_index"])
                for r in report.replans
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Stalls (robot still with a goal outstanding)", ""]
    if report.stalls:
        out += _table(
            ["start", "duration", "heading to waypoint"],
            ((rel(s.start_s), _fmt_s(s.duration_s), s.waypoint) for s in report.stalls[:limit]),
        )
    else:
        out.append("None.")
    out += [
        "",
        f"## Gaps in the pose stream (nominal period {report.pose_period_s * 1000:.0f} ms)",
        "",
    ]
    if report.pose_gaps:
        longest = sorted(report.pose_gaps, key=lambda g: -g.duration_s)[:limit]
        out += _table(["start", "gap"], ((rel(g.start_s), _fmt_s(g.duration_s)) for g in longest))
    else:
        out.append("None.")
    if report.notes:
        out += ["", "## Notes", ""] + [f"- {note}" for note in report.notes]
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
