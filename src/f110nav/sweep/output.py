"""What a sweep writes: the CSV (one row per drive), a summary table and the heatmap."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from f110nav.sweep.engine import Row

SUMMARY_COLUMNS = (
    "controller",
    "n",
    "|err| p50 mm",
    "p95 mm",
    "max mm",
    "T-T* p50 s",
    "max s",
    "viol.",
    "over.",
    "done",
    "failed",
)
#: A drive overshoots when it passes the goal by more than this [m] (the 1 mm tolerance).
OVERSHOOT_M = 0.001


def write_csv(rows: Sequence[Row], path: Path) -> None:
    """One row per drive; floats in full precision (repr), None as an empty cell."""
    if not rows:
        path.write_text("")
        return
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if v is None else (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


def failed(rows: Sequence[Row]) -> list[Row]:
    """The rows of scenarios that did not run (their `error` says why)."""
    return [r for r in rows if r.get("error")]


def summary(rows: Sequence[Row]) -> list[list[str]]:
    """Per controller: stop error, T - T*, violations, overshoots, completed and failed drives
    (the statistics over the drives that ran)."""
    table = []
    for controller in dict.fromkeys(str(r["controller"]) for r in rows):
        mine = [r for r in rows if r["controller"] == controller]
        ran = [r for r in mine if not r.get("error")]
        err = np.abs([_f(r["final_error_m"]) for r in ran]) * 1000.0
        excess = np.array([_f(r["excess_time_s"]) for r in ran])
        stats = ["-"] * 5
        if ran:
            stats = [f"{np.median(err):.3g}", f"{np.percentile(err, 95):.3g}", f"{err.max():.3g}"]
            stats += [f"{np.median(excess):+.3f}", f"{excess.max():+.3f}"]
        table.append(
            [
                controller,
                str(len(mine)),
                *stats,
                str(sum(_f(r["violations"]) > 0 for r in ran)),
                str(sum(_f(r["overshoot_m"]) > OVERSHOOT_M for r in ran)),
                str(sum(_f(r["completed"]) > 0 for r in ran)),
                str(len(mine) - len(ran)),
            ]
        )
    return table


def markdown(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def write_heatmap(rows: Sequence[Row], x: str, y: str, path: Path) -> None:
    """Median |stop error| and median T - T* over (x, y), one row of panels per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if not r.get("error")]
    controllers = list(dict.fromkeys(str(r["controller"]) for r in rows))
    xs, x_labels = _bins([r[x] for r in rows])
    ys, y_labels = _bins([r[y] for r in rows])
    fig, axes = plt.subplots(len(controllers), 2, figsize=(11, 3.6 * len(controllers)), squeeze=False)
    for row_axes, controller in zip(axes, controllers, strict=True):
        mine = [i for i, r in enumerate(rows) if r["controller"] == controller]
        for ax, (field, label, scale) in zip(
            row_axes,
            (("final_error_m", "median |stop error| [mm]", 1000.0), ("excess_time_s", "median T - T* [s]", 1.0)),
            strict=True,
        ):
            grid = np.full((len(y_labels), len(x_labels)), np.nan)
            for yi in range(len(y_labels)):
                for xi in range(len(x_labels)):
                    cell = [_f(rows[i][field]) for i in mine if xs[i] == xi and ys[i] == yi]
                    if cell:
                        values = np.abs(cell) if field == "final_error_m" else np.asarray(cell)
                        grid[yi, xi] = float(np.median(values)) * scale
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            fig.colorbar(image, ax=ax, label=label)
            ax.set_xticks(range(len(x_labels)), x_labels, rotation=45, ha="right", fontsize=8)
            ax.set_yticks(range(len(y_labels)), y_labels, fontsize=8)
            ax.set_xlabel(x)
            ax.set_ylabel(y)
            ax.set_title(f"{controller}: {label}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _bins(values: Sequence[object], most: int = 12) -> tuple[list[int], list[str]]:
    """Each value's cell index and the cell labels: distinct values, or `most` equal bins."""
    keys = ["preset" if v is None else v for v in values]
    distinct = list(dict.fromkeys(keys))
    numeric = all(isinstance(k, (int, float)) for k in distinct)
    if numeric:
        distinct.sort()
    if len(distinct) <= most or not numeric:
        where = {k: i for i, k in enumerate(distinct)}
        return [where[k] for k in keys], [f"{k:g}" if isinstance(k, float) else str(k) for k in distinct]
    arr = np.asarray(keys, dtype=float)
    edges = np.linspace(arr.min(), arr.max(), most + 1)
    cells = np.clip(np.searchsorted(edges, arr, side="right") - 1, 0, most - 1)
    labels = [f"{0.5 * (edges[i] + edges[i + 1]):.3g}" for i in range(most)]
    return [int(c) for c in cells], labels


def _f(value: object) -> float:
    return float(value) if isinstance(value, (int, float)) else math.nan
