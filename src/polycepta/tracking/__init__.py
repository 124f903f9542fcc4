"""The tracking stage: Kalman motion, cost matrices, gated appearance fusion, life cycle.

Names are imported lazily: ``polycepta.tracking.config`` (configuration only) loads no torch.
"""

from __future__ import annotations

from polycepta.lazy import lazy_getattr

_PUBLIC = {
    "FusionConfig": "polycepta.tracking.config",
    "ReidConfig": "polycepta.tracking.config",
    "TrackerConfig": "polycepta.tracking.config",
    "make_cue": "polycepta.tracking.cues",
    "MatchDiagnostics": "polycepta.tracking.sequence",
    "Tracker": "polycepta.tracking.tracker",
    "track_sequence": "polycepta.tracking.sequence",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_getattr(__name__, _PUBLIC)
