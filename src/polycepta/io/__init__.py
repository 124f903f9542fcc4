"""Strict readers and writers (MOTChallenge, KITTI) and frame sources.

Every reader turns bad input into an :class:`~polycepta.structures.InputError` that names the
file and, for text files, the 1-based line.

Names are imported lazily, on first use."""

from __future__ import annotations

from polycepta.lazy import lazy_getattr

_PUBLIC = {
    "FrameSource": "polycepta.io.frames",
    "ImageFolderSource": "polycepta.io.frames",
    "VideoSource": "polycepta.io.frames",
    "check_images": "polycepta.io.frames",
    "list_images": "polycepta.io.frames",
    "open_frames": "polycepta.io.frames",
    "read_image": "polycepta.io.frames",
    "KITTI_CLASSES": "polycepta.io.kitti",
    "KITTI_DISTRACTORS": "polycepta.io.kitti",
    "KittiLabels": "polycepta.io.kitti",
    "kitti_ignore_mask": "polycepta.io.kitti",
    "load_kitti_sequence": "polycepta.io.kitti",
    "parse_kitti_labels": "polycepta.io.kitti",
    "read_kitti_labels": "polycepta.io.kitti",
    "BoxesOutsideImageWarning": "polycepta.io.mot",
    "ScoreRule": "polycepta.io.scores",
    "apply_score_rule": "polycepta.io.scores",
    "auto_score_rule": "polycepta.io.scores",
    "clip_to_image": "polycepta.io.mot",
    "find_sequences": "polycepta.io.mot",
    "load_sequence": "polycepta.io.mot",
    "read_detections": "polycepta.io.mot",
    "read_gt": "polycepta.io.mot",
    "read_results": "polycepta.io.mot",
    "read_seqinfo": "polycepta.io.seqinfo",
    "write_detections": "polycepta.io.mot",
    "write_gt": "polycepta.io.mot",
    "write_results": "polycepta.io.mot",
    "write_seqinfo": "polycepta.io.seqinfo",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_getattr(__name__, _PUBLIC)
