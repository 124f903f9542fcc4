"""Figures of the study (matplotlib, Agg): similarity versus lifetime per method (the paper's
figure: P50 line, P10 line, 25-75 % band) and appearance-only switches per gap and method."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from polycepta.study.table import StudyResult

PANEL_COLUMNS = 3
PANEL_SIZE = (4.2, 3.0)  # inches per lifetime panel
BAR_FIGURE_HEIGHT = 4.0
BAR_WIDTH_PER_ROW = 1.1  # inches of bar plot per method
DPI = 110
P50_COLOUR, P10_COLOUR, BAND_COLOUR = "tab:blue", "tab:red", "lightsteelblue"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_lifetime(result: StudyResult, path: Path) -> Path:
    """One panel per method, shared axes: similarity at the curve gap vs frames since the
    object's first appearance, over the long-lived objects (see ``Windows``)."""
    plt = _pyplot()
    rows = result.rows
    config = result.config
    columns = min(PANEL_COLUMNS, len(rows))
    lines = math.ceil(len(rows) / columns)
    fig, axes = plt.subplots(
        lines,
        columns,
        figsize=(PANEL_SIZE[0] * columns, PANEL_SIZE[1] * lines),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    for ax, row in zip(axes.flat, rows, strict=False):
        c = row.curve
        centre = c.lifetime + config.curve_bin / 2
        ax.fill_between(centre, c.p25, c.p75, color=BAND_COLOUR, label="P25-P75")
        ax.plot(centre, c.p50, color=P50_COLOUR, lw=1.5, label="P50")
        ax.plot(centre, c.p10, color=P10_COLOUR, lw=1.2, label="P10")
        for edge in (config.windows.start_lifetime, config.windows.end_lifetime):
            ax.axvline(edge, color="grey", lw=0.6, ls=":")
        title = row.label if row.train is None else f"{row.label} [ep {row.epoch_note}]"
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(rows) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("lifetime (frames since first appearance)")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"cosine to X(t+{config.curve_gap})")
    axes.flat[0].legend(fontsize=8, loc="lower right")
    objects = rows[0].gaps.get(config.curve_gap)
    count = f"{objects.window_objects} objects, " if objects is not None else ""
    fig.suptitle(
        f"Estimate vs true appearance {config.curve_gap} frame(s) later ({count}"
        f"bins of {config.curve_bin} frames; dotted: start/end windows)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_switches(result: StudyResult, path: Path) -> Path:
    """Grouped bars: appearance-only identity switches of every method at every gap."""
    plt = _pyplot()
    rows, gaps = result.rows, result.config.gaps
    fig, ax = plt.subplots(figsize=(max(6.0, BAR_WIDTH_PER_ROW * len(rows) + 2), BAR_FIGURE_HEIGHT))
    x = np.arange(len(rows))
    width = 0.8 / len(gaps)
    for i, gap in enumerate(gaps):
        counts = [r.gaps[gap].switches for r in rows]
        pairs = rows[0].gaps[gap].pairs
        bars = ax.bar(
            x + (i - (len(gaps) - 1) / 2) * width, counts, width, label=f"k={gap} ({pairs} pairs)"
        )
        ax.bar_label(bars, fontsize=6, padding=1)
    ax.set_xticks(x, [r.label for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("appearance-only switches")
    ax.set_title("Identity switches by appearance alone, per gap k (lower is better)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_plots(out: Path, result: StudyResult) -> list[Path]:
    """study_lifetime_gap<k>.png and study_switches.png into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_lifetime(result, out / f"study_lifetime_gap{result.config.curve_gap}.png"),
        plot_switches(result, out / "study_switches.png"),
    ]
