"""The tracking stage: Kalman motion, cost matrices, gated appearance fusion, life cycle."""

from polycepta.tracking.config import FusionConfig, ReidConfig, TrackerConfig
from polycepta.tracking.cues import make_cue
from polycepta.tracking.tracker import MatchDiagnostics, Tracker, track_sequence

__all__ = [
    "FusionConfig",
    "MatchDiagnostics",
    "ReidConfig",
    "Tracker",
    "TrackerConfig",
    "make_cue",
    "track_sequence",
]
