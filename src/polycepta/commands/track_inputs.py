"""What `polycepta track` is given to track, checked and loaded before any model is: a
sequence folder, a dataset root or a video, with its detections or the detector to run."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from polycepta.structures import InputError, PolyceptaError, Sequence, SequenceInfo


@dataclass(frozen=True)
class DetectorSpec:
    """A YOLO- or SSD-layout ONNX person detector to run over a video's frames.

    Attributes:
        path: the .onnx file.
        min_score: detections scoring below this are dropped (None: the detector kind's
            default, :func:`polycepta.detection.load.load_detector`).
        shipped: the detector shipped with the package (said so in the messages).
        strips: an SSD detector's vertical strips per frame ("auto": by the frame's shape).
    """

    path: Path
    min_score: float | None = None
    shipped: bool = False
    strips: int | str = "auto"

    def load(self, threads: int = 2):
        """The detector, ``detector(image (H, W, 3) uint8 RGB) -> (n, 6)`` rows (every
        error names the file)."""
        from polycepta.detection.load import load_detector

        return load_detector(self.path, self.min_score, threads, self.strips)


@dataclass(frozen=True)
class InputOptions:
    """How the inputs are read.

    Attributes:
        det: one detections file (MOTChallenge det.txt rows) instead of each sequence's
            det/det.txt, or a video's detections.
        detector: for a video without ``det``: the ONNX detector to run (None: the shipped
            one).
        detector_min_score: its detections scoring below this are dropped.
        detector_strips: an SSD detector's strips per frame (:class:`DetectorSpec`).
        score_rule: the --min-score / --score-map rule (``resolve_score_rule``'s argument).
        needs_frames: the appearance cue reads pixels (every cue but none).
        render: the tracks will be drawn on the frames.
    """

    det: Path | None = None
    detector: Path | None = None
    detector_min_score: float | None = None
    detector_strips: int | str = "auto"
    score_rule: object = "auto"
    needs_frames: bool = True
    render: bool = False


@dataclass
class TrackInput:
    """One sequence to track.

    Attributes:
        sequence: its info and detections (``det`` None while ``detector`` is still to run).
        name: the stem of its results file (the sequence folder's name, as TrackEval looks
            results up, or the video's stem).
        video: the video's frame source; None for an image-folder sequence.
        detector: the detector to run over ``video`` before tracking.
    """

    sequence: Sequence
    name: str
    video: object | None = None
    detector: DetectorSpec | None = None


def load_inputs(
    source: Path, options: InputOptions, log: Callable[[str], None] = print
) -> list[TrackInput]:
    """The inputs ``source`` names (a sequence folder or its seqinfo.ini, a dataset root, or
    a video file), each checked and its detections read; errors name the file."""
    source = Path(source)
    if not source.exists():
        raise InputError(source, "no such file or folder")
    if source.is_file() and source.name != "seqinfo.ini":
        return [_video_input(source, options, log)]
    if options.detector is not None:
        raise PolyceptaError("--detector is for a video file; sequences bring det/det.txt")
    return _sequence_inputs(source, options, log)


def open_video(path: Path):
    """A VideoSource of ``path``, or an InputError that lists the accepted inputs: a file of
    any name is tried with OpenCV, the known video suffixes only change the message."""
    from polycepta.io.frames import VIDEO_EXTENSIONS, VideoSource

    try:
        video = VideoSource(path)
    except InputError:
        known = path.suffix.lower() in VIDEO_EXTENSIONS
        why = (
            "OpenCV cannot open this video (codec or damaged file?)"
            if known
            else ("not a video OpenCV can open, nor a seqinfo.ini")
        )
        raise InputError(
            path,
            f"{why}; SEQ_OR_DATASET is a video ({' '.join(VIDEO_EXTENSIONS)}, or any format "
            "OpenCV reads), a MOTChallenge sequence folder, its seqinfo.ini or a dataset root",
        ) from None
    if len(video) <= 0:
        raise InputError(path, "the video has no frames (or OpenCV cannot count them)")
    return video


def _video_input(path: Path, options: InputOptions, log) -> TrackInput:
    video = open_video(path)
    info = SequenceInfo(
        name=path.stem,
        frame_rate=video.frame_rate or 30.0,
        length=len(video),
        width=video.width,
        height=video.height,
    )
    sequence = Sequence(info=info, root=path.parent)
    if options.det is not None:
        det, sequence.score_rule = read_det_file(options.det, info, options.score_rule, True)
        sequence.det = _drop_beyond(det, info, options.det)
        log(f"{info.name}: detection scores: {sequence.score_rule}")
        return TrackInput(sequence, info.name, video)
    if options.detector is not None:
        detector = DetectorSpec(
            options.detector, options.detector_min_score, strips=options.detector_strips
        )
    else:
        detector = shipped_detector(options.detector_min_score, options.detector_strips)
    if detector is None:
        raise InputError(
            path,
            "a video needs --det FILE (its detections, MOTChallenge det.txt rows) or "
            "--detector FILE.onnx (a YOLO person detector); this installation ships none",
        )
    detector.load(threads=1)  # a model-file error now, before the backbone loads
    return TrackInput(sequence, info.name, video, detector)


def shipped_detector(
    min_score: float | None = None, strips: int | str = "auto"
) -> DetectorSpec | None:
    """The person detector shipped with the package, if this installation has it."""
    from polycepta.detection.load import shipped_detector_path

    path = shipped_detector_path()
    return DetectorSpec(path, min_score, True, strips) if path is not None else None


def read_det_file(path: Path, info: SequenceInfo, score_rule, beyond_length: bool = False):
    """(detections of ``path`` with their scores mapped, the rule in words); ``beyond_length``
    keeps frames past ``info.length`` (a video's detections may run past its end), else they
    are errors at their line."""
    from polycepta.io.mot import read_detections
    from polycepta.io.scores import apply_score_rule, resolve_score_rule

    det = read_detections(path, info, beyond_length=beyond_length)
    rule = resolve_score_rule(score_rule, det.score)
    return apply_score_rule(det, rule), rule.describe()


def _drop_beyond(det, info: SequenceInfo, path: Path):
    """Detections of frames past the video's last one are dropped with a warning (a det.txt
    of a longer cut of the same video)."""
    beyond = det.frame > info.length
    if beyond.any():
        print(
            f"warning: {path}: {int(beyond.sum())} detection rows of frames "
            f"{int(det.frame[beyond].min())}..{int(det.frame.max())} lie past the video's last "
            f"frame {info.length} and are dropped; tracking frames 1..{info.length}",
            file=sys.stderr,
        )
        det = det.select(~beyond)
    return det


def _sequence_inputs(source: Path, options: InputOptions, log) -> list[TrackInput]:
    from polycepta.io.frames import check_images
    from polycepta.io.mot import find_sequences, load_sequence

    folders = find_sequences(source)
    if options.det is not None and len(folders) > 1:
        raise PolyceptaError("--det names one detections file: give one sequence, not a dataset")
    inputs = []
    for folder in folders:
        with_det = options.det is None
        seq = load_sequence(folder, with_gt=False, with_det=with_det, score_rule=options.score_rule)
        if options.det is not None:
            seq.det, seq.score_rule = read_det_file(options.det, seq.info, options.score_rule)
        log(f"{seq.info.name}: detection scores: {seq.score_rule}")
        if options.needs_frames and seq.info.image_dir is None:
            raise InputError(
                folder, "no image folder: the appearance cue needs frames (or use --cue none)"
            )
        if options.render and seq.info.image_dir is None:
            raise InputError(folder, "no image folder (imDir of seqinfo.ini) to render")
        if seq.info.image_dir is not None and options.render:
            # Rendering reads the frames itself (tracking checks them in track_sequence).
            check_images(seq.info, allow_extra=True)
        if len(seq.det) == 0:
            print(f"warning: {seq.info.name}: the detections file has no rows", file=sys.stderr)
        inputs.append(TrackInput(seq, seq.root.name))
    return inputs
