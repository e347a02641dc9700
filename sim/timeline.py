"""The contact and exchange timeline of a run: what each robot did with every map it received, over time.

One row per robot, time on x, RMSD on y. Every considered map is a point at its
send time, in its sender's colour: a disc when accepted, a cross when rejected,
a star for the first accepted map (which has no RMSD); the dashed line is the
acceptance threshold (a map is accepted iff its RMSD reaches it). Maps received
but not considered (sender too far, no pose yet, ...) are ticks in a lane below
zero. Matplotlib without pyplot, so no global state and no display is needed.
"""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from common.files import write_bytes
from sim.map_figures import robot_colours
from sim.runner import RunResult

#: marker per outcome (matplotlib marker codes)
OUTCOME_MARKERS = {"accepted": "o", "rejected": "X", "first": "*", "ignored": "|"}
_ROW_INCHES, _WIDTH_INCHES, _DPI = 1.7, 10.0, 100  # 1000 px wide
#: margins around the rows and the gap between two (each row's title sits in its gap); the top margin holds
#: the figure's title, the legend's rows and the first row's title
_LEFT_INCHES, _RIGHT_INCHES, _BOTTOM_INCHES, _GAP_INCHES = 0.7, 0.15, 0.5, 0.35
_TITLE_INCHES, _LEGEND_ROW_INCHES, _LEGEND_COLUMNS = 0.55, 0.22, 6
_UNKNOWN_SENDER = (0.5, 0.5, 0.5)


def _rgb(bgr: tuple[int, int, int]) -> tuple[float, float, float]:
    return bgr[2] / 255, bgr[1] / 255, bgr[0] / 255


def timeline_figure(result: RunResult) -> Figure:
    """The timeline of ``result``: one axes per robot, in robot order, sharing the time axis."""
    robots = result.robots
    colours = {rid: _rgb(c) for rid, c in robot_colours(robots).items()}
    values = [d["rmsd"] or 0.0 for r in robots for d in r.protocol.get("decisions", [])]
    top = max([result.threshold or 0.0, *values]) * 1.15 or 1.0
    names = {r.robot_id: r.name for r in robots}
    handles = _legend(names, colours, result.threshold)
    top_inches = _TITLE_INCHES + _LEGEND_ROW_INCHES * -(-len(handles) // _LEGEND_COLUMNS)
    height = _ROW_INCHES * len(robots) + top_inches + _BOTTOM_INCHES
    figure = Figure(figsize=(_WIDTH_INCHES, height), dpi=_DPI)
    figure.subplots_adjust(  # fixed margins: a constrained layout would cost more than the drawing itself
        left=_LEFT_INCHES / _WIDTH_INCHES, right=1 - _RIGHT_INCHES / _WIDTH_INCHES,
        top=1 - top_inches / height, bottom=_BOTTOM_INCHES / height, hspace=_GAP_INCHES / (_ROW_INCHES - _GAP_INCHES),
    )
    axes = figure.subplots(len(robots), 1, sharex=True, squeeze=False)[:, 0]
    for ax, robot in zip(axes, robots):
        removed_at = None if robot.removed_at_step is None else robot.removed_at_step * result.duration / result.steps
        _draw_row(ax, robot.name, robot.protocol, colours, result.threshold, top, removed_at)
    axes[-1].set_xlim(0.0, result.duration)
    axes[-1].set_xlabel("simulated time [s] (send time of each map)")
    figure.legend(
        handles=handles, loc="upper center", ncols=_LEGEND_COLUMNS, fontsize=9,
        frameon=False, title=f"{result.scenario} seed {result.seed}: the maps each robot received", title_fontsize=12,
    )
    return figure


def write_timeline(result: RunResult, path: str | Path) -> Path:
    buffer = io.BytesIO()
    timeline_figure(result).savefig(buffer, format="png")
    return write_bytes(path, buffer.getvalue())


def _draw_row(ax, name: str, protocol: dict, colours: dict, threshold: float | None, top: float, removed_at) -> None:
    """One robot's row: its decisions by outcome, its ignored messages, the threshold, its removal."""
    events = {kind: ([], [], []) for kind in OUTCOME_MARKERS}  # stamps, values, colours
    for d in protocol.get("decisions", []):
        kind = "first" if d["rmsd"] is None else ("accepted" if d["accepted"] else "rejected")
        _add(events[kind], d["stamp"], d["rmsd"] or 0.0, colours.get(d["source"], _UNKNOWN_SENDER))
    for i in protocol.get("ignored_messages", []):
        _add(events["ignored"], i["stamp"], -0.07 * top, colours.get(i["source"], _UNKNOWN_SENDER))
    for kind, (stamps, values, cs) in events.items():
        if stamps:
            ax.scatter(
                stamps, values, c=cs, marker=OUTCOME_MARKERS[kind], s=160 if kind == "first" else 45, gid=kind,
                zorder=3, edgecolors="black" if kind in ("accepted", "first") else None, linewidths=0.6,
            )
    if threshold is not None:
        ax.axhline(threshold, color="0.35", linestyle="--", linewidth=1, gid="threshold")
    if removed_at is not None:
        ax.axvline(removed_at, color="black", linewidth=1.5, gid="removed")
    ax.axhline(0.0, color="0.8", linewidth=0.8)
    ax.set_ylim(-0.14 * top, top)
    ax.set_ylabel("RMSD")
    ax.set_title(
        f"{name}: {protocol.get('received', 0)} maps received, {protocol.get('considered', 0)} considered, "
        f"{protocol.get('accepted', 0)} accepted, {protocol.get('rejected', 0)} rejected",
        loc="left", fontsize=10,
    )
    ax.grid(axis="x", color="0.9")


def _add(event: tuple[list, list, list], stamp: float, value: float, colour) -> None:
    for column, item in zip(event, (stamp, value, colour)):
        column.append(item)


def _legend(names: dict[int, str], colours: dict, threshold: float | None) -> list[Line2D]:
    handles = [
        Line2D([], [], color=colours[rid], marker="s", linestyle="", markersize=9, label=f"from {name}")
        for rid, name in names.items()
    ]
    for kind, label in (("accepted", "accepted"), ("rejected", "rejected"), ("first", "first map (no RMSD)"),
                        ("ignored", "received, not considered")):
        marker = OUTCOME_MARKERS[kind]
        handles.append(Line2D([], [], color="0.3", marker=marker, linestyle="", markersize=8, label=label))
    if threshold is not None:
        handles.append(Line2D([], [], color="0.35", linestyle="--", label=f"threshold {threshold:g}"))
    return handles

