"""The tracking stage: Kalman motion, cost matrices, gated appearance fusion, life cycle.

Names are imported lazily: ``polycepta.tracking.config`` (configuration only) loads no torch.
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    "FusionConfig": "polycepta.tracking.config",
    "ReidConfig": "polycepta.tracking.config",
    "TrackerConfig": "polycepta.tracking.config",
    "make_cue": "polycepta.tracking.cues",
    "MatchDiagnostics": "polycepta.tracking.tracker",
    "Tracker": "polycepta.tracking.tracker",
    "track_sequence": "polycepta.tracking.tracker",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'polycepta.tracking' has no attribute {name!r}")
