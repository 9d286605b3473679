"""The paper's platform comparison ("Benefits of Physical Reconfiguration", Fig. 5) beside ours.

:func:`comparison_report` turns the four plans of :func:`planner.plan.compare_platforms` into the paper's
table: per platform the payload energy of each start (energy drawn from "the payload or integrated
task-bearing platform" before the task), the mean over the feasible starts, feasibility, and HARP's
reduction against each feasible baseline, ``1 - E_harp / E_baseline``. Where the goal and starts are the
paper's case 1, the paper's figures stand beside ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from planner.plan import Plan

XY = tuple[float, float]


@dataclass(frozen=True)
class PaperCase:
    """A comparison the paper reports: its inputs and its figures (payload Wh; None: infeasible)."""

    name: str
    goal: XY
    starts: tuple[XY, ...]
    payload_wh: dict[str, float | None]
    reductions_pct: dict[str, float]


PAPER_CASE_1 = PaperCase(
    name="case 1 (paper, Fig. 5)",
    goal=(25.0, 15.0),
    starts=((4.0, 4.0), (4.0, 15.0), (4.0, 26.0)),
    payload_wh={"harp": 4.18, "monolithic": 5.73, "aerial": 6.10, "ground": None},
    reductions_pct={"monolithic": 27.1, "aerial": 31.5},
)
"""Paper: mean payload energy over three starts, 4.18 < 5.73 < 6.10 Wh; the ground-only carrier cannot reach
the target; reductions of 27.1 % and 31.5 %."""


def paper_case(goal: XY, starts: list[XY]) -> PaperCase | None:
    """The paper's case these inputs are (same goal and starts within 1 cm), if any."""
    case = PAPER_CASE_1
    same = len(starts) == len(case.starts) and all(
        math.dist(a, b) < 0.01 for a, b in zip([goal, *starts], [case.goal, *case.starts], strict=True)
    )
    return case if same else None


def comparison_report(plans: dict[str, Plan], goal: XY, starts: list[XY]) -> dict[str, Any]:
    """The comparison as a JSON-ready dict: ``platforms`` (per platform ``payload_wh`` per start, None where
    infeasible, ``mean_payload_wh``, ``feasible``), ``reductions_pct`` (HARP against each feasible baseline),
    ``preset`` and ``paper`` (the paper's figures for these inputs, or None)."""
    platforms: dict[str, dict[str, Any]] = {}
    for name, p in plans.items():
        platforms[name] = {
            "payload_wh": [r.payload_energy_wh if r.feasible else None for r in p.routes],
            "mean_payload_wh": p.mean_energy("payload_energy_wh"),
            "feasible": f"{len(p.feasible_routes())} of {len(p.routes)}",
        }
    harp = platforms.get("harp", {}).get("mean_payload_wh")
    reductions = {}
    for name, row in platforms.items():
        if name != "harp" and harp is not None and row["mean_payload_wh"]:
            reductions[name] = 100.0 * (1.0 - harp / row["mean_payload_wh"])
    case = paper_case(goal, starts)
    paper = None
    if case is not None:
        paper = {"case": case.name, "payload_wh": case.payload_wh, "reductions_pct": case.reductions_pct}
    presets = {p.params.preset for p in plans.values()}
    return {
        "platforms": platforms,
        "reductions_pct": reductions,
        "preset": presets.pop() if len(presets) == 1 else "mixed",
        "paper": paper,
    }


def report_text(report: dict[str, Any], starts: list[XY]) -> str:
    """The report as a table for a terminal: ours, and the paper's column where the case is the paper's."""
    paper = report["paper"]
    head = ["platform", *(f"({x:g}, {y:g})" for x, y in starts), "mean Wh", "feasible"]
    if paper:
        head.append("paper Wh")
    rows = [head]
    for name, row in report["platforms"].items():
        cells = [_wh(v) if v is not None else "infeasible" for v in row["payload_wh"]]
        line = [name, *cells, _wh(row["mean_payload_wh"]), row["feasible"]]
        if paper:
            line.append(_wh(paper["payload_wh"].get(name)) if paper["payload_wh"].get(name) else "infeasible")
        rows.append(line)
    widths = [max(len(r[k]) for r in rows) for k in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(f"payload energy before the task (Wh), preset {report['preset']}")
    for name, pct in report["reductions_pct"].items():
        theirs = f" (paper {paper['reductions_pct'][name]:.1f} %)" if paper and name in paper["reductions_pct"] else ""
        change = f"{pct:.1f} % less" if pct >= 0 else f"{-pct:.1f} % more"
        lines.append(f"HARP against {name}: {change}{theirs}")
    if paper:
        lines.append(f"paper's figures: {paper['case']}; the goal and starts are the paper's")
    return "\n".join(lines)


def _wh(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"
