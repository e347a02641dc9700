"""One figure per swept key: what the protocol did and what the maps became, against the key's values.

Four panels, % accepted and % rejected (Table 4.1), global coverage and global
wall recall (against the true arena), the key's values on x. One line per
scenario (and per value of every other swept key); each point is the mean of
the seeds' values, its bar their standard deviation, the seed-to-seed spread.
A seed's value is its own table row (``sim.tables.summarise``), so the
numbers are the tables' formulas. Numeric values sit on a numeric axis,
others (lists, names) at even steps. Matplotlib without pyplot.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from common.files import write_bytes
from sim.tables import summarise

#: (panel title, table section, key)
PANELS = (
    ("% accepted", "table_4_1", "accepted_pct"),
    ("% rejected", "table_4_1", "rejected_pct"),
    ("global coverage", "ground_truth", "global_coverage"),
    ("global wall recall", "ground_truth", "global_wall_recall"),
)


def _numeric(values: Sequence) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def sweep_figure(measures: Sequence[dict], key: str) -> Figure:
    """The figure of swept ``key`` over the runs' ``measures`` (failed runs are left out)."""
    runs = [m for m in measures if "error" not in m and key in m.get("sweep", {})]
    values = list(dict.fromkeys(json.dumps(m["sweep"][key]) for m in runs))
    decoded = [json.loads(v) for v in values]
    numeric = _numeric(decoded)
    x_of = {v: (d if numeric else i) for i, (v, d) in enumerate(zip(values, decoded))}
    lines: dict[str, dict[str, list[dict]]] = {}
    for m in runs:
        others = ", ".join(f"{k}={v}" for k, v in m["sweep"].items() if k != key)
        line = m["scenario"] + (f" ({others})" if others else "")
        lines.setdefault(line, {}).setdefault(json.dumps(m["sweep"][key]), []).append(m)
    figure = Figure(figsize=(11.0, 8.0), dpi=100, layout="constrained")
    axes = figure.subplots(2, 2).ravel()
    for ax, (title, section, name) in zip(axes, PANELS):
        for line, by_value in lines.items():
            xs, means, spreads = [], [], []
            for value, group in by_value.items():
                seeds = [summarise([m])[section][name] for m in group]
                seeds = [s for s in seeds if s is not None]
                if seeds:
                    xs.append(x_of[value])
                    means.append(float(np.mean(seeds)))
                    spreads.append(float(np.std(seeds)))
            order = np.argsort(xs)
            ax.errorbar(np.array(xs)[order], np.array(means)[order], yerr=np.array(spreads)[order], marker="o", capsize=3, label=line)
        ax.set_title(title)
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
        if not numeric:
            ax.set_xticks(range(len(values)), [str(d) for d in decoded])
    axes[0].legend(fontsize="small")
    figure.suptitle(f"Sweep of {key}: mean over seeds, bars = seed-to-seed standard deviation")
    return figure


def write_sweep_figures(measures: Sequence[dict], keys: Sequence[str], folder: str | Path) -> list[Path]:
    """``<folder>/sweep_<key>.png`` for every swept key."""
    paths = []
    for key in keys:
        buffer = io.BytesIO()
        sweep_figure(measures, key).savefig(buffer, format="png")
        paths.append(write_bytes(Path(folder) / f"sweep_{key}.png", buffer.getvalue()))
    return paths
