"""The thesis' Tables 4.1-4.3 and our ground-truth table from a set of run measures.

Averages run over every robot of every seed of a scenario (and run variant:
odometry-only, faults). Table 4.1's percentages are ratios of those averages,
as the thesis computes them (16.64 received, 3.78 accepted -> 22.72 %).

* received: map messages delivered to the robot (broadcast, from everyone);
  considered: those from within ``max_distance``, which reach the RMSD gate;
  "no image": robots that never considered a message.
* Table 4.2: mean over robots (with orange pixels) and seeds of the share of a
  robot's orange pixels in the area free in all n, >= n-1, >= n-2 local maps.
* Table 4.3: robots that entered both rooms; robots whose global map holds
  free space, received from others, in a room they never entered.

The runs of a sweep (``sim.sweep``) are grouped by their swept values too,
which become columns of their own. A run that failed every attempt
(``sim.batch.failed_run``) is listed under its group with its error.
``tables.json`` holds every number except the run times, so that the same
seeds give the same file whichever executor ran them; the times are in
``tables.md`` and ``tables.csv``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from common.files import write_text
from sim.frame_measures import summarise_frames

#: The thesis' numbers (Tables 4.1-4.3; sims 1-6 = thesis-1..6).
THESIS_41 = {
    "thesis-1": (16.64, 3.78, 22.72, 0.48, 2.88, 8.00),
    "thesis-2": (30.06, 7.56, 25.15, 0.00, 0.00, 0.00),
    "thesis-3": (35.62, 3.10, 8.70, 6.72, 18.87, 4.00),
    "thesis-4": (32.70, 1.78, 5.44, 6.04, 18.47, 24.00),
    "thesis-5": (58.00, 2.00, 3.45, 12.66, 21.83, 4.00),
    "thesis-6": (88.95, 3.65, 4.10, 4.92, 5.53, 5.00),
}
THESIS_42 = {
    "thesis-1": (11.58, 53.00, 83.00),
    "thesis-2": (9.71, 52.00, 78.00),
    "thesis-3": (3.72, 29.00, 67.00),
    "thesis-4": (0.00, 19.00, 43.00),
    "thesis-5": (28.40, 68.00, 83.00),
}
THESIS_43 = {"thesis-4": (20.00, 28.00), "thesis-5": (26.00, 2.00)}

COLUMNS_41 = ("received", "accepted", "accepted_pct", "rejected", "rejected_pct", "no_image_pct")


def variant(settings: dict) -> str:
    """A short label for what a run changed from the scenario's defaults ('' for none)."""
    parts = []
    swarm, faults = settings.get("swarm", {}), settings.get("faults", {})
    if swarm.get("pose_source") == "odometry":
        parts.append("odometry-only")
    if faults.get("drop_probability"):
        parts.append(f"drop {faults['drop_probability']:.0%}")
    if faults.get("slam_down"):
        parts.append("SLAM down " + ",".join(map(str, faults["slam_down"])))
    if faults.get("remove"):
        parts.append("removed " + ",".join(f"{r}@{s}" for r, s in faults["remove"].items()))
    if faults.get("latency"):
        parts.append(f"latency {faults['latency']} s")
    return ", ".join(parts)


def _mean(values: Iterable[float | None]) -> float | None:
    v = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.mean(v)) if v else None


def _pct(part: float | None, whole: float | None) -> float | None:
    return 100.0 * part / whole if part is not None and whole else None


def summarise(records: Sequence[dict]) -> dict:
    """One group of runs (same scenario, variant and swept values) -> every table's row."""
    runs = [r for r in records if "error" not in r]
    head = _head(records[0])
    if failed := [{"seed": r["seed"], "error": r["error"]} for r in records if "error" in r]:
        head["failed"] = failed
    if not runs:
        return {**head, "seeds": [], "robots": 0}
    robots = [r for run in runs for r in run["robots"]]
    received = _mean(r["received"] for r in robots)
    accepted = _mean(r["accepted"] for r in robots)
    rejected = _mean(r["rejected"] for r in robots)
    row: dict = {
        **head,
        "seeds": sorted(run["seed"] for run in runs),
        "robots": len(robots),
        "table_4_1": {
            "received": received,
            "considered": _mean(r["considered"] for r in robots),
            "accepted": accepted,
            "accepted_pct": _pct(accepted, received),
            "rejected": rejected,
            "rejected_pct": _pct(rejected, received),
            "no_image_pct": 100.0 * float(np.mean([r["considered"] == 0 for r in robots])),
            "maps_sent": _mean(r["maps_sent"] for r in robots),
        },
    }
    levels = sorted({k for r in robots if r["orange_correspondence"] for k in r["orange_correspondence"]}, key=int, reverse=True)
    row["table_4_2"] = {
        f"free_in_{k}": _pct(_mean((r["orange_correspondence"] or {}).get(k) for r in robots), 1.0) for k in levels
    }
    if runs[0]["rooms"] >= 2:
        rooms = runs[0]["rooms"]
        row["table_4_3"] = {
            "explored_all_rooms_pct": 100.0 * float(np.mean([len(r["rooms_entered"] or []) >= rooms for r in robots])),
            "received_unexplored_room_pct": 100.0 * float(np.mean([bool(r["received_unexplored_room"]) for r in robots])),
        }
    truth = {}
    for which in ("global", "local"):
        scores = [r[f"{which}_vs_truth"] for r in robots if r[f"{which}_vs_truth"]]
        for key in ("coverage", "free_precision", "wall_recall"):
            truth[f"{which}_{key}"] = _mean(s[key] for s in scores)
    truth["ate_estimate_m"] = _mean(r["ate_estimate"] for r in robots)
    truth["ate_odometry_m"] = _mean(r["ate_odometry"] for r in robots)
    row["ground_truth"] = truth
    if frames := summarise_frames(robots):
        row["frames"] = frames
    row["speed"] = {
        "wall_time_s": _mean(run["wall_time_s"] for run in runs),
        "cpu_time_s": _mean(run.get("cpu_time_s") for run in runs),
        "real_time_factor": _mean(run["real_time_factor"] for run in runs),
    }
    return row


def _head(record: dict) -> dict:
    head = {"scenario": record["scenario"], "variant": variant(record["settings"])}
    return {**head, "sweep": record["sweep"]} if record.get("sweep") else head


def build_tables(measures: Iterable[dict]) -> list[dict]:
    """Group run measures by scenario, variant and swept values, in first-seen order, and summarise each group."""
    groups: dict[str, list[dict]] = {}
    for m in measures:
        groups.setdefault(json.dumps(_head(m), sort_keys=True), []).append(m)
    return [summarise(runs) for runs in groups.values()]


def swept_keys(rows: Sequence[dict]) -> list[str]:
    """The swept keys of ``rows``, in first-seen order."""
    return list(dict.fromkeys(key for row in rows for key in row.get("sweep", {})))


# --- writing ----------------------------------------------------------------------------
def _fmt(value, digits: int = 2) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _label(row: dict) -> str:
    return row["scenario"] + (f" ({row['variant']})" if row["variant"] else "")


def _seeds(row: dict) -> str:
    s = row["seeds"]
    if not s:
        return "–"
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 1 else ",".join(map(str, s))


def markdown(rows: Sequence[dict], with_thesis: bool = True) -> str:
    """Every table in Markdown: one line per row with runs (a swept key is a column after "run"), then the
    runs that failed with their errors."""
    keys = swept_keys(rows)
    head, rule = "| run | " + "".join(f"{k} | " for k in keys), "|---|" + "---|" * len(keys)

    def run(row: dict) -> str:
        return f"| {_label(row)} | " + "".join(f"{_fmt(row.get('sweep', {}).get(k))} | " for k in keys)

    def thesis(row: dict, numbers: dict) -> tuple | None:
        plain = with_thesis and not row["variant"] and not row.get("sweep")
        return numbers.get(row["scenario"]) if plain else None

    blank = "| *thesis* | " + "| " * len(keys)
    measured = [r for r in rows if "table_4_1" in r]
    out = io.StringIO()
    w = out.write
    w("## Table 4.1: image messages exchanged (mean per robot and run)\n\n")
    w(f"{head}seeds | received | considered | accepted | % accepted | rejected | % rejected | % robots no image |\n")
    w(f"{rule}---|---|---|---|---|---|---|---|\n")
    for row in measured:
        t = row["table_4_1"]
        w(f"{run(row)}{_seeds(row)} | {_fmt(t['received'])} | {_fmt(t['considered'])} | {_fmt(t['accepted'])} | "
          f"{_fmt(t['accepted_pct'])} | {_fmt(t['rejected'])} | {_fmt(t['rejected_pct'])} | {_fmt(t['no_image_pct'])} |\n")
        if a := thesis(row, THESIS_41):
            w(f"{blank}1-10 | {a[0]:.2f} | | {a[1]:.2f} | {a[2]:.2f} | {a[3]:.2f} | {a[4]:.2f} | {a[5]:.2f} |\n")
    rows42 = [r for r in measured if r["table_4_2"]]
    if rows42:
        w("\n## Table 4.2: orange pixels of the global maps in the local maps' agreed free area (%)\n\n")
        w(f"{head}free in all n | free in >= n-1 | free in >= n-2 |\n{rule}---|---|---|\n")
        for row in rows42:
            v = list(row["table_4_2"].values()) + [None] * 3
            w(f"{run(row)}{_fmt(v[0])} | {_fmt(v[1])} | {_fmt(v[2])} |\n")
            if a := thesis(row, THESIS_42):
                w(f"{blank}{a[0]:.2f} | {a[1]:.2f} | {a[2]:.2f} |\n")
    rows43 = [r for r in measured if "table_4_3" in r]
    if rows43:
        w("\n## Table 4.3: exploration of the two rooms (%)\n\n")
        w(f"{head}robots that explored both rooms | robots with received data about a room they never entered |\n{rule}---|---|\n")
        for row in rows43:
            t = row["table_4_3"]
            w(f"{run(row)}{_fmt(t['explored_all_rooms_pct'])} | {_fmt(t['received_unexplored_room_pct'])} |\n")
            if a := thesis(row, THESIS_43):
                w(f"{blank}{a[0]:.2f} | {a[1]:.2f} |\n")
    w("\n## Maps against the true arena, trajectory error (beyond the thesis)\n\n")
    w(f"{head}global coverage | global free precision | global wall recall | local coverage | local free precision | "
      f"local wall recall | ATE estimate [m] | ATE odometry [m] |\n{rule}---|---|---|---|---|---|---|---|\n")
    for row in measured:
        g = row["ground_truth"]
        w(f"{run(row)}{_fmt(g['global_coverage'], 3)} | {_fmt(g['global_free_precision'], 3)} | "
          f"{_fmt(g['global_wall_recall'], 3)} | {_fmt(g['local_coverage'], 3)} | {_fmt(g['local_free_precision'], 3)} | "
          f"{_fmt(g['local_wall_recall'], 3)} | {_fmt(g['ate_estimate_m'], 3)} | {_fmt(g['ate_odometry_m'], 3)} |\n")
    rows_frames = [r for r in measured if "frames" in r]
    if rows_frames:
        w("\n## Frame alignment (frames: unknown; ordered pairs of robots whose camera saw the other)\n\n")
        w(f"{head}pairs met | confirmed % | false confirmations | median time to confirm [s] | median error [m] | "
          f"median error [deg] | largest error [m] | withdrawn |\n{rule}---|---|---|---|---|---|---|---|\n")
        for row in rows_frames:
            f = row["frames"]
            w(f"{run(row)}{f['pairs_met']} | {_fmt(f['confirmed_pct'], 1)} | {f['false_confirmations']} | "
              f"{_fmt(f['median_time_to_confirmation_s'], 1)} | {_fmt(f['median_error_m'], 3)} | "
              f"{_fmt(f['median_error_deg'], 2)} | {_fmt(f['max_error_m'], 3)} | {f['withdrawals']} |\n")
    w(f"\n## Speed\n\n{head}wall time per run [s] | CPU time per run [s] | real-time factor |\n{rule}---|---|---|\n")
    for row in measured:
        s = row["speed"]
        w(f"{run(row)}{_fmt(s['wall_time_s'], 1)} | {_fmt(s['cpu_time_s'], 1)} | {_fmt(s['real_time_factor'], 1)} |\n")
    failed = [(row, f) for row in rows for f in row.get("failed", [])]
    if failed:
        w(f"\n## Failed runs (every attempt)\n\n{head}seed | error |\n{rule}---|---|\n")
        for row, f in failed:
            w(f"{run(row)}{f['seed']} | {f['error'].replace('|', '/')} |\n")
    return out.getvalue()


def flat_row(row: dict) -> dict:
    flat = {"scenario": row["scenario"], "variant": row["variant"], **row.get("sweep", {}), "seeds": _seeds(row), "robots": row["robots"]}
    for section in ("table_4_1", "table_4_2", "table_4_3", "ground_truth", "frames", "speed"):
        for key, value in row.get(section, {}).items():
            flat[f"{section}.{key}"] = value
    if row.get("failed"):
        flat["failed"] = "; ".join(f"seed {f['seed']}: {f['error']}" for f in row["failed"])
    return flat


def write_tables(rows: Sequence[dict], out: str | Path) -> list[Path]:
    """``tables.json`` (every row but its run times), ``tables.csv`` (one line per run group) and ``tables.md``
    in ``out``, each replaced atomically."""
    out = Path(out)
    paths = [out / "tables.json", out / "tables.csv", out / "tables.md"]
    write_text(paths[0], json.dumps([{k: v for k, v in r.items() if k != "speed"} for r in rows], indent=1) + "\n")
    flats = [flat_row(r) for r in rows]
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(dict.fromkeys(k for f in flats for k in f)))
    writer.writeheader()
    writer.writerows(flats)
    write_text(paths[1], text.getvalue())
    write_text(paths[2], "# Simulated swarm runs\n\n" + markdown(rows))
    return paths
