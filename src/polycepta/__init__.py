"""Polycepta: multi-object tracking with learned, recursive per-object appearance states.

Public names are imported lazily so that ``import polycepta`` (and the CLI's ``--help``) stay fast.
"""

from __future__ import annotations

from polycepta.lazy import lazy_getattr

__version__ = "0.1.0"

_PUBLIC = {
    "PolyceptaConfig": "polycepta.appearance.model",
    "Polycepta": "polycepta.appearance.model",
    "AppearanceStateBank": "polycepta.appearance.states",
    "load_backbone": "polycepta.embedding.backbone",
    "Tracker": "polycepta.tracking.tracker",
    "TrackerConfig": "polycepta.tracking.config",
    "FrameDetections": "polycepta.tracking.frame",
    "FrameTracks": "polycepta.tracking.frame",
    "TrackHistory": "polycepta.tracking.sequence",
    "AppearanceOptions": "polycepta.tracking.build",
    "build_tracker": "polycepta.tracking.build",
    "TrackerFactory": "polycepta.tracking.build",
    "load_sequence": "polycepta.io.mot",
    "read_image": "polycepta.io.frames",
    "write_results": "polycepta.io.mot",
    "BoxTable": "polycepta.structures",
    "Sequence": "polycepta.structures",
    "SequenceInfo": "polycepta.structures",
    "PolyceptaError": "polycepta.structures",
    "InputError": "polycepta.structures",
}

__all__ = [*sorted(_PUBLIC), "__version__"]

__getattr__ = lazy_getattr(__name__, _PUBLIC)
