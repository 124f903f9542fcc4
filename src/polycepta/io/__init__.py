"""Strict readers and writers (MOTChallenge, KITTI) and frame sources.

Every reader turns bad input into an :class:`~polycepta.structures.InputError` that names the
file and, for text files, the 1-based line.
"""

from polycepta.io.frames import (
    FrameSource,
    ImageFolderSource,
    VideoSource,
    check_images,
    list_images,
    open_frames,
    read_image,
)
from polycepta.io.kitti import (
    KITTI_CLASSES,
    KITTI_DISTRACTORS,
    KittiLabels,
    kitti_ignore_mask,
    load_kitti_sequence,
    parse_kitti_labels,
    read_kitti_labels,
)
from polycepta.io.mot import (
    BoxesOutsideImageWarning,
    ScoreRule,
    apply_score_rule,
    auto_score_rule,
    clip_to_image,
    find_sequences,
    load_sequence,
    read_detections,
    read_gt,
    read_results,
    read_seqinfo,
    write_detections,
    write_gt,
    write_results,
    write_seqinfo,
)

__all__ = [
    "KITTI_CLASSES",
    "KITTI_DISTRACTORS",
    "BoxesOutsideImageWarning",
    "FrameSource",
    "ImageFolderSource",
    "KittiLabels",
    "ScoreRule",
    "VideoSource",
    "apply_score_rule",
    "auto_score_rule",
    "check_images",
    "clip_to_image",
    "find_sequences",
    "kitti_ignore_mask",
    "list_images",
    "load_kitti_sequence",
    "load_sequence",
    "open_frames",
    "parse_kitti_labels",
    "read_detections",
    "read_gt",
    "read_image",
    "read_kitti_labels",
    "read_results",
    "read_seqinfo",
    "write_detections",
    "write_gt",
    "write_results",
    "write_seqinfo",
]
