"""Configuration of the ByteTrack-style tracker and of the paper's adaptive gated fusion.

Every threshold the tracker uses is a field here. Without an appearance cue the defaults are
ByteTrack's (Zhang et al., ECCV 2022, ``yolox/tracker/byte_tracker.py``) except that its
duplicate removal is left out (measured and not kept: docs/experiments.md); the tracker also
Kalman-predicts tentative tracks (ByteTrack leaves them in place) and computes IoU without
ByteTrack's +1 pixel.
Score thresholds refer to detection scores in [0, 1].
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from polycepta.fields import checked_json_values
from polycepta.structures import PolyceptaError

# ``buffer_seconds * frame_rate`` is rounded to this many decimals before ``ceil`` so that
# products such as 0.1 s * 30 fps = 3.0000000000000004 give 3 frames, not 4.
_FRAME_COUNT_DECIMALS = 6

OUTPUT_BOXES = ("kalman", "detection")
CMC_METHODS = ("none", "sparse")
# Stage-1 association rules (polycepta.tracking.fusion): the paper's weighted fusion,
# BoT-SORT's gated minimum, and ours (the minimum with each pair's appearance weighed, and a
# logistic regression over each pair's evidence, fitted on the training halves).
FUSION_RULES = ("paper", "elapsed", "min", "evidence", "learned")


@dataclass(frozen=True)
class FusionConfig:
    """The paper's adaptive gated fusion of trajectory cost and appearance similarity.

    With C_k the trajectory cost (1 - IoU here) and M_p the cosine similarity:
    ``C~_k = min(C_k, beta_k) / beta_k`` and ``C~_p = (1 - max(M_p, beta_p)) / (1 - beta_p)``,
    fused as ``alpha * C~_k + (1 - alpha) * C~_p`` when both cues exist for a pair.

    Attributes:
        alpha: weight of the trajectory cost when both cues are available, at
            ``frame_rates[0]`` fps and below (the paper's single weight; see ``alpha_high``).
        beta_p: appearance-similarity floor; similarities at or below it all cost 1.
        beta_k: trajectory-cost ceiling; costs at or above it all count as 1. The default 1.0
            leaves 1 - IoU (already in [0, 1]) unchanged, so that without appearance the
            stage-1 cost is exactly ByteTrack's and ``match_thresh_high`` keeps its meaning.
        motion_gate: forbid (cost +inf) pairs whose trajectory cost is >= beta_k whenever a
            motion estimate exists. The paper's formula caps such a pair's trajectory term at 1,
            so a strong appearance match alone could still pass the assignment threshold with no
            overlap at all (alpha + (1 - alpha) * C~_p <= threshold); the gate keeps the formula
            intact for every other pair and stops those jumps. Pairs that have only appearance
            (no valid motion estimate) are never gated.
        alpha_high: weight of the trajectory cost at high frame rates, or None to use
            ``alpha`` at every frame rate. Boxes move less between frames the higher the frame
            rate, so IoU is the more reliable cue there: the weight is ``alpha`` at or below
            ``frame_rates[0]``, ``alpha_high`` at or above ``frame_rates[1]``, linear in
            log(frame rate) between. Defaults (alpha 0.3, alpha_high 0.7, beta_p 0) chosen
            for the shipped person-ReID backbone on the training halves (10 halves at 7, 14,
            25 and 30 fps; docs/results.md): its matched pairs' cosine sits far above its
            other pairs', so appearance earns a larger weight than the paper's 0.5 with
            ImageNet features, and no floor.
        frame_rates: (low, high) frames per second where ``alpha`` and ``alpha_high`` apply.
        rule: the stage-1 rule, one of :data:`FUSION_RULES` (:mod:`polycepta.tracking.fusion`);
            ``alpha``, ``alpha_high``, ``beta_p`` and ``beta_k`` serve the ``paper`` rule,
            the fields below the others.
        proximity_iou: ``min`` and ``evidence``: appearance counts only for pairs overlapping
            at least this IoU (BoT-SORT's proximity threshold, 1 - 0.5).
        appearance_thresh: ``min`` and ``evidence``: appearance distances ``(1 - cos) / 2``
            above this count as no evidence (BoT-SORT 0.25).
        margin: ``evidence``: a pair's appearance counts fully when its similarity exceeds every
            rival's in its row and column by this much, linearly less below.
        age_seconds: ``evidence``: appearance taught this many seconds ago counts exp(-1).
        calibrate: every rule sees each cosine as the probability that the pair is one
            person, from this sequence's own cosines so far
            (:mod:`polycepta.tracking.calibration`), instead of the cosine itself.
        pair_scorer: ``learned``: the scorer file (:mod:`polycepta.tracking.pair_scorer`);
            None: the one shipped in ``polycepta/models/pair_scorer.json``.
    """

    alpha: float = 0.3
    beta_p: float = 0.0
    beta_k: float = 1.0
    motion_gate: bool = True
    alpha_high: float | None = 0.7
    frame_rates: tuple[float, float] = (10.0, 25.0)
    rule: str = "paper"
    proximity_iou: float = 0.5
    appearance_thresh: float = 0.25
    margin: float = 0.1
    age_seconds: float = 2.0
    calibrate: bool = False
    pair_scorer: str | None = None

    def __post_init__(self) -> None:
        if self.rule not in FUSION_RULES:
            raise PolyceptaError(
                f"fusion rule must be one of {', '.join(FUSION_RULES)}, got {self.rule!r}"
            )
        for name in ("proximity_iou", "appearance_thresh"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise PolyceptaError(f"fusion {name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.margin < math.inf:
            raise PolyceptaError(f"fusion margin must be finite and >= 0, got {self.margin}")
        if not 0.0 < self.age_seconds <= math.inf:
            raise PolyceptaError(f"fusion age_seconds must be > 0, got {self.age_seconds}")
        rates = tuple(float(v) for v in self.frame_rates)
        object.__setattr__(self, "frame_rates", rates)  # JSON grids give lists
        if len(rates) != 2 or not 0 < rates[0] < rates[1]:
            raise PolyceptaError(
                f"fusion frame_rates must be (low, high) with 0 < low < high, got {rates}"
            )
        if self.alpha_high is not None and not 0.0 <= self.alpha_high <= 1.0:
            raise PolyceptaError(f"fusion alpha_high must be in [0, 1], got {self.alpha_high}")
        if not 0.0 <= self.alpha <= 1.0:
            raise PolyceptaError(f"fusion alpha must be in [0, 1], got {self.alpha}")
        if not -1.0 <= self.beta_p < 1.0:
            raise PolyceptaError(f"fusion beta_p must be in [-1, 1), got {self.beta_p}")
        if not self.beta_k > 0.0:
            raise PolyceptaError(f"fusion beta_k must be > 0, got {self.beta_k}")

    def at_frame_rate(self, frame_rate: float) -> FusionConfig:
        """This fusion with ``alpha`` set for ``frame_rate`` (see ``alpha_high``); the result
        has ``alpha_high`` None, so that ``alpha`` is the weight the fusion uses. The
        ``elapsed`` rule sets the weight per track from seconds and is returned unchanged."""
        if self.alpha_high is None or self.rule in ("elapsed", "evidence"):
            return self
        low, high = self.frame_rates
        t = (math.log(frame_rate) - math.log(low)) / (math.log(high) - math.log(low))
        t = min(max(t, 0.0), 1.0)
        alpha = self.alpha + t * (self.alpha_high - self.alpha)
        return dataclasses.replace(self, alpha=alpha, alpha_high=None)


# Fusion fields measured and removed (docs/experiments.md), with the value each had by default,
# which is what the tracker now always does: a saved config naming one at that value still
# loads; any other value is refused.
RETIRED_FUSION_FIELDS = {"center": 0.0}


def fusion_from_dict(values: dict) -> FusionConfig:
    """A FusionConfig from JSON fields (``--tracker-config``, tuning grids); a retired field is
    accepted at its old default and ignored, refused at any other value."""
    values = dict(values)
    for name, neutral in RETIRED_FUSION_FIELDS.items():
        if name in values and (value := values.pop(name)) != neutral:
            raise PolyceptaError(
                f"fusion {name} = {value!r} is no longer supported: the option was measured and "
                f"removed (docs/experiments.md); leave it out or set it to {neutral}"
            )
    try:
        return FusionConfig(**checked_json_values(FusionConfig, values))
    except ValueError as exc:
        raise PolyceptaError(f"fusion {exc}") from None


@dataclass(frozen=True)
class TrackerConfig:
    """Thresholds and life-cycle settings of :class:`polycepta.tracking.tracker.Tracker`.

    Association stages (as ByteTrack): 1) detections with score > ``high_thresh`` against all
    confirmed tracks (tracked and lost) with the fused cost; 2) detections with score in
    (``low_thresh``, ``high_thresh``] against the still-unmatched tracked (not lost) tracks with
    1 - IoU; 3) the remaining high detections against tentative tracks with 1 - IoU; 4) a new
    track for each remaining high detection with score >= ``new_track_thresh``.

    Attributes:
        high_thresh: score above which a detection is "high" (ByteTrack ``track_thresh``).
        low_thresh: score above which a detection joins stage 2; lower ones are dropped.
        new_track_thresh: minimum score to start a track (ByteTrack ``det_thresh``,
            track_thresh + 0.1).
        match_thresh_high: stage-1 limit on the (fused, normalised) cost (ByteTrack 0.8).
        match_thresh_low: stage-2 limit on 1 - IoU (ByteTrack 0.5).
        match_thresh_unconfirmed: stage-3 limit on 1 - IoU (ByteTrack 0.7).
        fuse_score: ByteTrack's ``fuse_score``: the motion cost of stages 1 and 3 becomes
            1 - IoU * detection score, so that confident detections win ties.
        min_hits: matched frames (the first one included) for a tentative track to be confirmed;
            ByteTrack's rule is 2. A tentative track missed once is removed.
        confirm_on_first_frame: tracks started in the first frame are confirmed at once
            (ByteTrack), so that the first frame has output.
        max_age: frames a lost track is kept (predicted by the Kalman filter) before removal;
            None derives it from ``buffer_seconds``.
        buffer_seconds: lost-track buffer in seconds, used when ``max_age`` is None:
            ``ceil(buffer_seconds * frame_rate)`` frames (ByteTrack: 30 frames at 30 fps).
        appearance_buffer_seconds: the buffer when the tracker has an appearance cue, or None
            for ``buffer_seconds``: a lost track that appearance can still re-identify is worth
            keeping longer than one only motion could find again. Chosen on the training
            halves (docs/results.md, 2026-12-24): 3 s gives 43.0 HOTA against 42.3 at 1 s
            (held-out 45.0 against 44.5), while motion only loses with a longer buffer (39.2
            at 3 s against 39.5).
        motion_valid_frames: a lost track's Kalman estimate counts as a valid motion cue
            (gamma_k = 1) for this many frames after its last match; after that it can only be
            matched by appearance. Tracks that are not lost always have a valid estimate.
            None: always valid (plain ByteTrack).
        std_weight_position: Kalman process/measurement noise of positions, relative to the box
            height (ByteTrack/DeepSORT 1/20).
        std_weight_velocity: Kalman process noise of velocities, relative to the box height
            (ByteTrack/DeepSORT 1/160).
        fusion: the paper's gated fusion used in stage 1.
        min_crop_width: detections narrower than this (pixels) have no valid appearance.
        min_crop_height: detections lower than this (pixels) have no valid appearance.
        per_class: tracks only match detections of their own class.
        appearance_lost_only: use appearance (gamma_p = 1) only for lost tracks, whose motion
            estimate has drifted; tracked tracks are associated by motion alone.
        output_box: "kalman" (Kalman-updated box, as ByteTrack) or "detection" (the matched
            detection box).
        embed_when_clear: embed every high detection. The default False skips the crops whose
            match is clear by motion alone (:func:`polycepta.tracking.cost.clear_by_motion`:
            exactly one track overlaps the detection, at IoU >= ``clear_iou``, and neither
            overlaps anything else at IoU > ``apart_iou``), unless that track's appearance is
            ``refresh_frames`` or more frames old; such pairs are fused on motion alone and
            the track's appearance keeps its last crop. It embeds 0.38-0.85 of the crops on the
            shared sequences (MOT16-04: 51.8 -> 61.1 frames/s) with scores within 0.2 HOTA
            (docs/results.md).
        learn_max_overlap: a matched crop teaches the track's appearance (the EMA, or the
            state and memory) only if its box overlaps no other detection of the frame above
            this IoU: an overlapped crop shows part of someone else. None: every valid crop
            teaches. The crop is used for matching either way. Off by default: on the
            training halves 0.1 gained 0.3 HOTA with 13 fewer switches (reid), on the held-out
            halves it lost 0.7 HOTA with 6 more (docs/results.md).
        camera_motion: camera-motion compensation before association, one of
            ``CMC_METHODS``: "none", or "sparse" (the frame-to-frame similarity from sparse
            optical flow applied to every track's Kalman state,
            :mod:`polycepta.tracking.camera_motion`); it needs every frame's image. Off by
            default: it tracks every static sequence exactly as without it and lifts the
            moving MOT16 cuts (37.5 -> 38.6 HOTA), but the whole `track MOT16-09` command
            with it takes 13-17 % more CPU (its estimate 0.6 ms a frame on its own), over the
            10 % a default may cost (docs/results.md, 2026-12-24).
        cascade_seconds: stage 1 first matches the tracked tracks and those lost for at most
            this many seconds, then the longer-lost ones to the high detections left
            (DeepSORT's matching cascade, in two steps); None: all together (ByteTrack).
        recover_iou: after stage 1, the confirmed tracks it left unmatched are matched to the
            high detections left by the IoU of their last observed box (OC-SORT's
            observation-centric recovery), fused with appearance by the same rule; pairs
            overlapping less than this do not count. None: no recovery step.
        iou_buffer, iou_buffer_per_second: stage 1 compares boxes widened on every side by
            ``iou_buffer + iou_buffer_per_second * seconds since the track's last box`` of
            their size (buffered IoU, C-BIoU); 0 and 0: plain IoU.
        reidentify_chi2, reidentify_similarity: a lost track may match a detection it no
            longer overlaps on appearance alone when the detection's centre lies inside its
            Kalman gate (squared Mahalanobis distance at most ``reidentify_chi2``, 2 degrees
            of freedom; 5.99 is the 95 % gate) and their cosine is at least
            ``reidentify_similarity`` and, under the sequence's own calibration of cosines
            (:mod:`polycepta.tracking.calibration`), the posterior of one person at least
            ``reidentify_probability``, and the pair is the most alike of its row and of
            its column (no other track looks more like the detection, no other detection
            more like the track). None: never (the motion gate forbids such pairs). With
            lost tracks kept 3 s (``appearance_buffer_seconds``), a posterior of 0.9 let a
            synthetic crossing's track take a look-alike (cosine 0.91) 1.3 s later; 0.97 and
            the mutual-best rule stop it and track the shared halves exactly as 0.9 did.
            Defaults (the 99.9 % gate, cosine 0.8) chosen on the training halves; re-measured
            after the embedding-cache fix (docs/results.md, 2026-12-24, 1 s buffer): HOTA 42.0
            -> 42.3 there, held-out 44.4 -> 44.5, full TUD-Stadtmitte 37.5 -> 38.2. The
            posterior floor keeps generic ImageNet features, whose different people also
            reach 0.8, from re-identifying on the cosine floor alone.
    """

    high_thresh: float = 0.5
    low_thresh: float = 0.1
    new_track_thresh: float = 0.6
    match_thresh_high: float = 0.8
    match_thresh_low: float = 0.5
    match_thresh_unconfirmed: float = 0.7
    fuse_score: bool = True
    min_hits: int = 2
    confirm_on_first_frame: bool = True
    max_age: int | None = None
    buffer_seconds: float = 1.0
    appearance_buffer_seconds: float | None = 3.0
    motion_valid_frames: int | None = None
    std_weight_position: float = 1.0 / 20
    std_weight_velocity: float = 1.0 / 160
    fusion: FusionConfig = field(default_factory=FusionConfig)
    min_crop_width: float = 8.0
    min_crop_height: float = 16.0
    per_class: bool = False
    appearance_lost_only: bool = False
    output_box: str = "kalman"
    embed_when_clear: bool = False
    clear_iou: float = 0.5
    apart_iou: float = 0.1
    refresh_frames: int = 10
    learn_max_overlap: float | None = None
    camera_motion: str = "none"
    cascade_seconds: float | None = None
    recover_iou: float | None = None
    iou_buffer: float = 0.0
    iou_buffer_per_second: float = 0.0
    reidentify_chi2: float | None = 13.8
    reidentify_similarity: float = 0.8
    reidentify_probability: float = 0.97

    def __post_init__(self) -> None:
        if self.cascade_seconds is not None and not 0.0 <= self.cascade_seconds < math.inf:
            raise PolyceptaError(f"cascade_seconds must be finite, >= 0: {self.cascade_seconds}")
        if not (0.0 <= self.iou_buffer < math.inf and 0.0 <= self.iou_buffer_per_second < math.inf):
            raise PolyceptaError("iou_buffer and iou_buffer_per_second must be finite and >= 0")
        if self.reidentify_chi2 is not None and not 0.0 < self.reidentify_chi2 < math.inf:
            raise PolyceptaError(f"reidentify_chi2 must be finite and > 0: {self.reidentify_chi2}")
        if not -1.0 <= self.reidentify_similarity <= 1.0:
            raise PolyceptaError(
                f"reidentify_similarity must be in [-1, 1], got {self.reidentify_similarity}"
            )
        if not 0.0 <= self.reidentify_probability <= 1.0:
            raise PolyceptaError(
                f"reidentify_probability must be in [0, 1], got {self.reidentify_probability}"
            )
        if self.recover_iou is not None and not 0.0 < self.recover_iou <= 1.0:
            raise PolyceptaError(f"recover_iou must be in (0, 1], got {self.recover_iou}")
        if self.camera_motion not in CMC_METHODS:
            raise PolyceptaError(
                f"camera_motion must be one of {', '.join(CMC_METHODS)}, got {self.camera_motion!r}"
            )
        if self.learn_max_overlap is not None and not 0.0 <= self.learn_max_overlap <= 1.0:
            raise PolyceptaError(f"learn_max_overlap: in [0, 1], not {self.learn_max_overlap}")
        if not 0.0 <= self.apart_iou < self.clear_iou <= 1.0:
            raise PolyceptaError(
                f"need 0 <= apart_iou < clear_iou <= 1, got {self.apart_iou}, {self.clear_iou}"
            )
        if self.low_thresh > self.high_thresh:
            raise PolyceptaError(
                f"low_thresh ({self.low_thresh}) must not exceed high_thresh ({self.high_thresh})"
            )
        if self.min_hits < 1:
            raise PolyceptaError(f"min_hits must be >= 1, got {self.min_hits}")
        if self.max_age is not None and self.max_age < 0:
            raise PolyceptaError(f"max_age must be >= 0, got {self.max_age}")
        if not 0 <= self.buffer_seconds < math.inf:
            raise PolyceptaError(
                f"buffer_seconds must be finite and >= 0, got {self.buffer_seconds}"
            )
        if self.output_box not in OUTPUT_BOXES:
            raise PolyceptaError(
                f"output_box must be one of {', '.join(OUTPUT_BOXES)}, got {self.output_box!r}"
            )

    def max_age_frames(self, frame_rate: float, appearance: bool = False) -> int:
        """Frames a lost track is kept: ``max_age``, or the buffer in seconds (the appearance
        buffer for a tracker with an appearance cue) times the frame rate, rounded up."""
        if self.max_age is not None:
            return self.max_age
        seconds = self.buffer_seconds
        if appearance and self.appearance_buffer_seconds is not None:
            seconds = self.appearance_buffer_seconds
        return math.ceil(round(seconds * frame_rate, _FRAME_COUNT_DECIMALS))


REID_MODES = ("last", "ema", "adaptive", "gallery")
CUE_NAMES = ("none", "reid", "polycepta")
# Every spelling of a cue that commands, grids and the library take: a reid cue may name its mode.
CUE_SPELLINGS = ("none", "reid", *(f"reid-{m}" for m in REID_MODES), "polycepta")


def parse_cue(spelling: str) -> tuple[str, str | None]:
    """A cue as commands and grids spell it -> (cue name, reid mode or None).

    "reid-MODE" (MODE one of REID_MODES) is the reid cue with that mode; "none", "reid" and
    "polycepta" name a cue alone. Anything else is the one unknown-cue error.
    """
    name, _, mode = str(spelling).partition("-")
    if spelling not in CUE_SPELLINGS:
        raise PolyceptaError(
            f"unknown appearance cue {spelling!r}: choose one of {', '.join(CUE_SPELLINGS)}"
        )
    return name, mode or None


@dataclass(frozen=True)
class ReidConfig:
    """Settings of the ``reid`` appearance cue (a static-embedding baseline for Polycepta).

    Attributes:
        mode: "last" keeps each track's last matched embedding; "ema" keeps an exponential
            moving average of its matched embeddings (BoT-SORT's smoothed feature);
            "adaptive" is Deep OC-SORT's average whose momentum rises to 1 as the detection's
            score falls; "gallery" keeps the last matched embeddings (DeepSORT's budget) and
            gives each pair the cosine of the detection with its nearest member
            (:mod:`polycepta.tracking.gallery`).
        momentum: EMA weight of the old feature: ``f <- momentum * f + (1 - momentum) * new``,
            then L2-normalised (BoT-SORT uses 0.9).
    """

    mode: str = "ema"
    momentum: float = 0.9

    def __post_init__(self) -> None:
        if self.mode not in REID_MODES:
            raise PolyceptaError(f"reid mode must be one of {', '.join(REID_MODES)}: {self.mode!r}")
        if not 0.0 <= self.momentum < 1.0:
            raise PolyceptaError(f"reid momentum must be in [0, 1), got {self.momentum}")
