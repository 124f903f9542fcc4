"""``supervision.Detections`` (Roboflow's detection type) in and out of the tracker.

Needs the optional ``supervision`` package (``pip install 'polycepta[supervision]'``)::

    import supervision as sv
    from polycepta.adapters.supervision import from_supervision, to_supervision

    detections = sv.Detections.from_ultralytics(model(frame)[0])  # or any other source
    tracks = tracker.update(from_supervision(detections), frame_rgb)
    tracked = to_supervision(tracks, detections)  # detections with tracker_id set
"""

from __future__ import annotations

import numpy as np

from polycepta.structures import PolyceptaError


def _supervision():
    try:
        import supervision
    except ModuleNotFoundError:
        raise PolyceptaError(
            "the supervision adapters need the supervision package: "
            "pip install 'polycepta[supervision]'"
        ) from None
    return supervision


def from_supervision(detections, default_score: float | None = None) -> np.ndarray:
    """``Tracker.update`` rows from a ``supervision.Detections``.

    Returns (n, 5) ``x1, y1, x2, y2, score`` or, when the detections carry ``class_id``, (n, 6)
    with the class. Scores must lie in [0, 1] (a detector's confidences do); detections
    without confidences (ground truth, some converters) are refused unless ``default_score``
    gives them one.
    """
    xyxy = np.asarray(detections.xyxy, dtype=np.float64).reshape(-1, 4)
    if detections.confidence is None:
        if default_score is None:
            raise PolyceptaError(
                "these supervision Detections have no confidence: pass default_score "
                "(e.g. 1.0) to track them"
            )
        score = np.full(len(xyxy), float(default_score))
    else:
        score = np.asarray(detections.confidence, dtype=np.float64).reshape(-1)
    finite = score[np.isfinite(score)]
    if len(finite) and (finite.min() < 0 or finite.max() > 1):
        raise PolyceptaError(
            f"detection confidences must lie in [0, 1], got {finite.min():g}..{finite.max():g}"
        )
    columns = [xyxy, score[:, None]]
    if detections.class_id is not None:
        columns.append(np.asarray(detections.class_id, dtype=np.float64).reshape(-1, 1))
    return np.concatenate(columns, axis=1)


def to_supervision(tracks: np.ndarray, detections=None):
    """A ``supervision.Detections`` of ``Tracker.update``'s output.

    tracks: (k, 7) ``x1, y1, x2, y2, track_id, score, det_index`` or (k, 8) with a class
    column before ``det_index``. Without ``detections``: the tracker's boxes, confidences,
    class ids (when present) and ``tracker_id``; ``data["det_index"]`` keeps each row's index
    into the input. With the ``detections`` that were passed to ``update``: those rows
    (boxes, masks, data as the detector gave them) in track order, with ``tracker_id`` set.
    """
    sv = _supervision()
    tracks = np.asarray(tracks, dtype=np.float64)
    if tracks.ndim != 2 or tracks.shape[1] not in (7, 8):
        raise PolyceptaError(
            f"tracks must be (k, 7) or (k, 8) Tracker.update rows, got {tracks.shape}"
        )
    track_id = tracks[:, 4].astype(int)
    det_index = tracks[:, -1].astype(int)
    if detections is not None:
        if len(det_index) and det_index.max() >= len(detections):
            raise PolyceptaError("tracks refer to more detections than were given")
        chosen = detections[det_index]
        chosen.tracker_id = track_id
        return chosen
    return sv.Detections(
        xyxy=tracks[:, :4].copy(),
        confidence=tracks[:, 5].copy(),
        class_id=tracks[:, 6].astype(int) if tracks.shape[1] == 8 else None,
        tracker_id=track_id,
        data={"det_index": det_index},
    )
