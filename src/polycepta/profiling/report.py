"""The efficiency report: what each stage is, its rate and latency, the paper's figures
beside them, and the report as a terminal table, markdown and JSON."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from polycepta.io.files import write_text_atomic

# Paper, Table "Computational throughput" (Hz): an RTX 3080 Laptop GPU with an AMD Ryzen 9, the
# authors' pipeline (Polycepta inside RobMOT).
PAPER_HZ = {
    "features": 124.78,
    "states": 377.16,
    "association": 2713.25,
    "full": 90.57,
}
PAPER_SETUP = "RTX 3080 laptop GPU, their pipeline"
PAPER_LABELS = {
    "features": "Feature Extraction (MobileNetV3-Small)",
    "states": "Polycepta (Inference & State Evolution)",
    "association": "Object Association",
    "full": "Full System Total",
}
# The tracking issue's targets (frames/s): the motion-only tracker on MOT16-09 public detections,
# and the full system on 2 cores.
TARGET_HZ = {"motion": 1000.0, "full": 30.0}

# Every stage measured, in pipeline order: key -> (what was timed, the paper's row or None).
STAGES = {
    "decode": ("Image decoding (JPEG read)", None),
    "features/torch-eager": ("Feature extraction, torch eager (crop_batch + backbone)", "features"),
    "features/torch-channels-last": (
        "Feature extraction, torch channels_last (crop_batch + backbone)",
        "features",
    ),
    "features/onnxruntime": ("Feature extraction, onnxruntime (crop_batch + backbone)", "features"),
    "states/bank": (
        "Polycepta state bank, the tracker's step runtime (predict + update + bookkeeping)",
        "states",
    ),
    "states/step-eager": ("Polycepta step (x, h) -> (x_hat, h), eager", "states"),
    "states/step-torchscript": ("Polycepta step (x, h) -> (x_hat, h), TorchScript", "states"),
    "association/tracker": (
        "Association: Tracker.update, Polycepta cue, embeddings precomputed",
        "association",
    ),
    "association/fusion-assignment": (
        "Association without the state-bank time (fusion + assignment + Kalman)",
        "association",
    ),
    "association/motion-only": ("Motion-only tracker (no appearance cue)", None),
    "full/onnxruntime": (
        "Full system, onnxruntime (decode + crops + backbone + states + association)",
        "full",
    ),
    "full/torch-channels-last": (
        "Full system, torch channels_last (decode + crops + backbone + states + association)",
        "full",
    ),
    "full/onnxruntime-read-ahead": (
        "Full system, onnxruntime, next frames decoded ahead (as `polycepta track` runs)",
        "full",
    ),
    "full/stages-summed": (
        "Sum of the stages above (decode + the first full system's features + association)",
        None,
    ),
}
PERCENTILE_HIGH = 95  # tail latency reported next to the median


@dataclass(frozen=True)
class StageRate:
    """One timed stage.

    Attributes:
        key: stable identifier, e.g. "features/onnxruntime".
        label: what was timed, for tables.
        component: the paper's row it corresponds to (a key of :data:`PAPER_HZ`), or None.
        frames: timed frames.
        seconds: summed seconds of the timed frames.
        items: crops through the backbone (feature extraction) or tracks stepped (states),
            else None; ``item_name`` says which.
        median_ms, p95_ms: per-frame latency.
    """

    key: str
    label: str
    component: str | None
    frames: int
    seconds: float
    median_ms: float
    p95_ms: float
    items: int | None = None
    item_name: str | None = None

    @property
    def hz(self) -> float:
        """Frames per second."""
        return self.frames / self.seconds

    @property
    def items_per_s(self) -> float | None:
        return None if self.items is None else self.items / self.seconds

    @classmethod
    def from_times(
        cls,
        key: str,
        label: str,
        component: str | None,
        seconds: np.ndarray,
        items: int | None = None,
        item_name: str | None = None,
    ) -> StageRate:
        """seconds: (F,) per timed frame."""
        seconds = np.asarray(seconds, dtype=np.float64)
        return cls(
            key=key,
            label=label,
            component=component,
            frames=len(seconds),
            seconds=float(seconds.sum()),
            median_ms=float(np.median(seconds) * 1e3),
            p95_ms=float(np.percentile(seconds, PERCENTILE_HIGH) * 1e3),
            items=items,
            item_name=item_name,
        )

    def to_dict(self) -> dict:
        out = asdict(self)
        out["hz"] = self.hz
        out["items_per_s"] = self.items_per_s
        if self.component is not None:
            out["paper_hz"] = PAPER_HZ[self.component]
            out["ratio_to_paper"] = self.hz / PAPER_HZ[self.component]
        return out


@dataclass
class ThroughputReport:
    """Everything :func:`measure_throughput` found.

    Attributes:
        sequence: sequence name; frames: timed frames; warmup_frames: untimed ones before them.
        threads: CPU threads used; image_size: (width, height).
        mean_detections: detections per timed frame (after the score rule).
        mean_embedded: crops the full system's tracker embedded per timed frame (high-score
            detections whose pair motion does not settle).
        mean_state_updates: tracks whose appearance state was stepped, per timed frame.
        model: which Polycepta model ran; weights: which backbone weights.
        stages: the timed stages, in pipeline order.
        machine: CPU, versions, date, load average before and after.
    """

    sequence: str
    frames: int
    warmup_frames: int
    threads: int
    image_size: tuple[int, int]
    mean_detections: float
    mean_embedded: float
    mean_state_updates: float
    model: str
    weights: str
    stages: list[StageRate]
    machine: dict

    def stage(self, key: str) -> StageRate:
        for stage in self.stages:
            if stage.key == key:
                return stage
        raise KeyError(key)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["stages"] = [s.to_dict() for s in self.stages]
        out["paper_hz"] = dict(PAPER_HZ)
        out["paper_setup"] = PAPER_SETUP
        out["targets_hz"] = dict(TARGET_HZ)
        return out


# --------------------------------------------------------------------------- tables

TABLE_HEADER = (
    "component",
    "ours (Hz)",
    "ours (items/s)",
    "median / p95 ms",
    f"paper (Hz; {PAPER_SETUP})",
    "ours / paper",
    "target (Hz)",
)


def _number(value: float) -> str:
    return f"{value:,.0f}" if value >= 100 else f"{value:,.1f}"


def _target(stage: StageRate) -> str:
    key = (
        "motion"
        if stage.key == "association/motion-only"
        else "full"
        if stage.component == "full"
        else None
    )
    if key is None:
        return ""
    met = "met" if stage.hz >= TARGET_HZ[key] else "NOT met"
    return f">= {TARGET_HZ[key]:,.0f} ({met})"


def table_rows(report: ThroughputReport) -> list[tuple[str, ...]]:
    """One row per stage, columns as :data:`TABLE_HEADER`."""
    rows = []
    for stage in report.stages:
        items = "" if stage.items is None else f"{_number(stage.items_per_s)} {stage.item_name}/s"
        paper = ratio = ""
        if stage.component is not None:
            paper_hz = PAPER_HZ[stage.component]
            paper = f"{paper_hz:,.2f} ({PAPER_LABELS[stage.component]})"
            ratio = f"{stage.hz / paper_hz:.2f}"
        latency = f"{stage.median_ms:.2f} / {stage.p95_ms:.2f}"
        rows.append((stage.label, _number(stage.hz), items, latency, paper, ratio, _target(stage)))
    return rows


def summary_lines(report: ThroughputReport) -> list[str]:
    m = report.machine
    width, height = report.image_size
    return [
        f"Sequence {report.sequence} ({width}x{height}): {report.frames} timed frames after "
        f"{report.warmup_frames} warm-up frames; {report.threads} threads "
        "(torch, onnxruntime, OpenCV).",
        f"Detections per frame: {report.mean_detections:.2f} (after the score rule); "
        f"{report.mean_embedded:.2f} embedded by the tracker; "
        f"{report.mean_state_updates:.2f} appearance-state updates.",
        f"Model: {report.model}. Backbone weights: {report.weights}.",
        f"Machine: {m['cpu']}, {m['cores']} cores visible; torch {m['torch']}, onnxruntime "
        f"{m['onnxruntime']}, OpenCV {m['opencv']}, numpy {m['numpy']}; {m['date']}; load "
        f"average {m['load_average_before']} before, {m['load_average_after']} after.",
    ]


def format_table(report: ThroughputReport) -> str:
    """The report as aligned plain text for the terminal."""
    rows = [TABLE_HEADER, *table_rows(report)]
    widths = [max(len(r[c]) for r in rows) for c in range(len(TABLE_HEADER))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join([*summary_lines(report), "", *(line.rstrip() for line in lines)])


def format_markdown(report: ThroughputReport) -> str:
    """The report as a markdown table (for the README) with its summary lines above."""
    lines = [f"- {line}" for line in summary_lines(report)]
    lines += ["", "| " + " | ".join(TABLE_HEADER) + " |", "|---|" + "---:|" * 5 + "---|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(report)]
    return "\n".join(lines) + "\n"


def write_json(report: ThroughputReport, path: str | Path) -> Path:
    text = json.dumps(report.to_dict(), indent=2, allow_nan=False) + "\n"
    write_text_atomic(path, text, encoding="utf-8")
    return Path(path)


def write_markdown(report: ThroughputReport, path: str | Path) -> Path:
    write_text_atomic(path, format_markdown(report), encoding="utf-8")
    return Path(path)
