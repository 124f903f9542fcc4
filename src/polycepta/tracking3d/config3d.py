"""Configuration of the 3D tracker (every threshold a field) and of its 2D+3D fusion.

Scores are the detector's raw scores: the RobMOT detection files hold logits (a score of
-2.1972 is probability 0.1, the files' cut), so the thresholds here are logits too.
Defaults were chosen on the ten KITTI training sequences outside the val split (see
``bench/kitti3d.py`` and ``docs/kitti3d.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from polycepta.structures import PolyceptaError
from polycepta.tracking.config import FusionConfig
from polycepta.tracking3d.cost3d import COST_NAMES, GIOU_COSTS

OUTPUT_BOXES_3D = ("kalman", "detection")


@dataclass(frozen=True)
class Fusion2DConfig:
    """The paper's second setting: 2D image detections fused with the 3D ones.

    Each 3D detection is projected into the image; a 2D detection overlapping it with IoU
    >= ``match_iou`` (one-to-one, Hungarian) *confirms* it: its availability flags are then
    gamma_3d = gamma_2d = 1, an unmatched 3D detection has gamma_2d = 0, an unmatched 2D box
    gamma_3d = 0 (section "Integration into MOT Benchmarks: Adaptive Gated Fusion").

    Attributes:
        match_iou: 2D IoU for a 2D box to confirm a projected 3D detection.
        min_score_2d: 2D detections below this score are ignored (RRC scores are in 0.1..1).
        confirmed_is_high: a confirmed 3D detection joins the first (high-score) stage
            whatever its 3D score: two sensors agreeing is better evidence than one score.
        confirmed_starts_tracks: a confirmed 3D detection may start a track whatever its 3D
            score (else ``new_track_score`` applies to it as to any detection).
        keep_alive: an unconfirmed 2D box may match (2D IoU >= ``keep_alive_iou``) the
            projection of a 3D track that no 3D detection matched; the track's age is then
            reset (not its 3D state: a 2D box carries no depth).
        keep_alive_iou: 2D IoU for that match.
        output_kept: also report a track kept alive this way, with the 2D box of the 2D
            detection and its predicted 3D box.
        output_confirming_box: a track matched by a confirmed 3D detection is reported with
            the confirming 2D detection's box instead of its projected 3D box: the camera
            detector draws the image box more exactly than a projected LiDAR box, whose depth
            error shifts it (KITTI scores the 2D box at IoU 0.5).
        min_confirmed_fraction: ghost-track removal with the camera (after the sequence,
            like ``min_track_evidence``): a track is reported only if a 2D detection
            confirmed its matched 3D detection in at least this fraction of its 3D-matched
            frames (0: off). On KITTI training the camera saw nearly every true car's boxes
            and hardly any of the long false tracks' (docs/kitti3d.md).
    """

    match_iou: float = 0.5
    min_score_2d: float = 0.0
    confirmed_is_high: bool = True
    confirmed_starts_tracks: bool = True
    keep_alive: bool = True
    keep_alive_iou: float = 0.5
    output_kept: bool = True
    output_confirming_box: bool = False
    min_confirmed_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("match_iou", "min_score_2d", "keep_alive_iou", "min_confirmed_fraction"):
            if math.isnan(getattr(self, name)):
                raise PolyceptaError(f"fusion2d {name}: not a number (NaN)")
        if not 0 <= self.min_confirmed_fraction <= 1:
            raise PolyceptaError("fusion2d min_confirmed_fraction must be in [0, 1]")


@dataclass(frozen=True)
class Tracker3DConfig:
    """Thresholds and life cycle of :class:`polycepta.tracking3d.tracker3d.Tracker3D`.

    Stages (ByteTrack's, in 3D): 1) detections with score > ``high_score`` against every track
    with the fused cost; 2) detections with score in (``low_score``, ``high_score``] against
    the tracks stage 1 left, motion only; 3) a new track for each unmatched high detection with
    score >= ``new_track_score``. Lower scores are dropped.

    Attributes:
        cost: trajectory cost C_k: "dist" (centre distance, metres), "iou_bev" or "iou_3d"
            (1 - IoU of the rotated boxes), "giou_bev" or "giou_3d" (1 - GIoU, in [0, 2)).
        dist_gate: "dist": pairs at or beyond this many metres are never matched (beta_k).
        iou_min: "iou_*": pairs with IoU at or below this are never matched (beta_k = 1 - it).
        dist_gate_per_miss: "dist": a track's gate grows by this many metres per frame it
            went unmatched (a coasting track's prediction drifts; 0: one gate for all).
        dist_gate_per_speed: "dist": a track's gate grows by this times its estimated speed
            (metres per frame): a fast car's prediction is further off (0: off).
        dist_gate_max: the largest gate those two may grow to (metres).
        giou_min: "giou_*": pairs with GIoU at or below this are never matched (beta_k =
            1 - it); GIoU is negative for boxes that do not overlap. 0 (overlapping boxes
            only) beat -0.25 and -0.5 on the KITTI training sequences (docs/kitti3d.md).
        giou_reach: "giou_*": pairs whose bottom centres are this many metres or more apart
            are not scored (GIoU -1, never matched): a cheap pre-gate.
        high_score: detections above this (raw score) are "high".
        low_score: detections at or below this are dropped.
        new_track_score: minimum raw score to start a track.
        match_thresh: limit on the fused, normalised cost in [0, 1] (1: only the gate).
        match_by_age: stage 1 in order of frames since the last match (DeepSORT's matching
            cascade): tracks matched last frame take their detections first, then those
            missed once, and so on; False: every track in one assignment.
        rematch_dist_gate: a cascade round for lost tracks (CasTrack / PC3T style): after
            stages 1 and 2, confirmed tracks still unmatched vs the high detections still
            unmatched, by centre distance below this looser gate (metres), before those
            detections start tracks; 0: no such round.
        birth_velocity_gate: a new track's velocity starts from the nearest detection of
            the previous frame that neither matched a track nor started one, if it lies
            closer than this (metres; one-to-one): a car often shows first as a low box no
            track takes; 0: new tracks start at rest.
        birth_velocity_std: the standard deviation of that velocity prior (metres per
            frame; the difference of two noisy boxes).
        min_hits: matched frames for a tentative track to be confirmed (and reported).
        confirm_on_first_frame: tracks started in the first frame are confirmed at once.
        max_age: frames a confirmed track is kept without a match (predicted), then removed.
        max_age_per_hit: a confirmed track may coast ``floor(max_age_per_hit * hits)``
            frames longer than ``max_age`` (hits: its matched frames), up to ``max_age_cap``:
            a long-lived track is more likely a real car hidden for a while than a false one.
        max_age_cap: the longest coasting that ``max_age_per_hit`` allows (frames; never
            below ``max_age``).
        tentative_max_age: the same for a tentative track (0: removed when missed once).
        ego_motion: keep tracks in world coordinates using the ego poses (ego-motion
            compensation); False tracks in each frame's camera coordinates.
        output_box: report the Kalman-updated box ("kalman", as AB3DMOT) or the matched
            detection ("detection").
        coast_output_frames: a confirmed track that no 3D detection matched for at most this
            many frames is still reported, with its predicted box (RobMOT's output of short
            gaps: a LiDAR miss of one or two frames is not a car leaving); 0: only matched
            tracks are reported.
        coast_min_confidence: coasted boxes are reported only for tracks whose confidence
            (below) is at least this: the gap of a track built on weak detections is more
            likely the end of a false track.
        confidence_momentum: a track's confidence is the running mean of its matched
            detections' scores, ``c <- m c + (1 - m) score`` (a new track: its first score).
        output_min_confidence: tracks whose confidence is below this are not reported (they
            are still tracked and matched).
        min_track_evidence: whole-sequence ghost-track removal (as RobMOT does it): after
            the last frame, a track is reported (in
            every frame it was reported) only if its evidence reached this; 0: off, the
            output is decided frame by frame (online). A false track is short and weakly
            scored, which only its whole life shows; with it, ``min_hits`` 1 reports a true
            track from its first frame instead of dropping its first frames.
        evidence_per_logit: each frame a 3D detection matched the track adds
            ``1 + evidence_per_logit * max(score - high_score, 0)`` to its evidence (0:
            evidence = matched frames).
        max_track_length: whole-sequence removal of tracks whose reported boxes are longer
            than this on average (metres; inf: off): KITTI's "Car" excludes trucks, buses
            and trailers, which LiDAR detectors trained on cars still box now and then.
        evidence_per_missed_frame: each frame between a track's first and last 3D match
            in which no 3D detection matched it and no 2D box kept it takes this off its
            evidence (0: gaps cost nothing): a track the detector keeps losing is more
            likely a false one.
        measurement_std_per_logit: a detection scoring ``d`` logits below ``high_score`` is
            trusted less in the Kalman update: its measurement standard deviations are
            multiplied by ``1 + measurement_std_per_logit * d`` (0: every detection alike).
        *_std: Kalman noise standard deviations (metres, radians, per frame): position, yaw
            and size for the initial state, the process and the measurement; velocities for
            the initial state and the process.
        alpha, beta_p: the gated fusion's prior weight of the trajectory cost and its
            appearance-similarity floor (section "Integration into MOT Benchmarks: Adaptive
            Gated Fusion"); they only matter when an appearance cue is available.
        min_crop_width, min_crop_height: projected boxes smaller than this (pixels) have no
            valid appearance (gamma_p = 0).
        fusion2d: the second setting (2D + 3D detections).
    """

    cost: str = "dist"
    dist_gate: float = 2.0
    iou_min: float = 0.01
    dist_gate_per_miss: float = 0.0
    dist_gate_per_speed: float = 0.0
    dist_gate_max: float = 4.0
    giou_min: float = 0.0
    giou_reach: float = 5.0
    high_score: float = 2.0
    low_score: float = -2.5
    new_track_score: float = 2.0
    match_thresh: float = 1.0
    match_by_age: bool = False
    rematch_dist_gate: float = 0.0
    birth_velocity_gate: float = 0.0
    birth_velocity_std: float = 1.0
    min_hits: int = 2
    confirm_on_first_frame: bool = True
    max_age: int = 10
    max_age_per_hit: float = 0.0
    max_age_cap: int = 40
    tentative_max_age: int = 0
    ego_motion: bool = True
    output_box: str = "kalman"
    coast_output_frames: int = 0
    coast_min_confidence: float = float("-inf")
    confidence_momentum: float = 0.5
    output_min_confidence: float = float("-inf")
    min_track_evidence: float = 0.0
    evidence_per_logit: float = 0.25
    evidence_per_missed_frame: float = 0.0
    max_track_length: float = math.inf
    measurement_std_per_logit: float = 0.0
    init_position_std: float = 1.0
    init_yaw_std: float = 0.5
    init_size_std: float = 0.5
    init_velocity_std: float = 3.0
    process_position_std: float = 0.1
    process_yaw_std: float = 0.05
    process_size_std: float = 0.02
    process_velocity_std: float = 0.2
    measurement_position_std: float = 0.3
    measurement_yaw_std: float = 0.3
    measurement_size_std: float = 0.2
    alpha: float = 0.5
    beta_p: float = 0.5
    min_crop_width: float = 8.0
    min_crop_height: float = 16.0
    fusion2d: Fusion2DConfig = field(default_factory=Fusion2DConfig)

    def __post_init__(self) -> None:
        numbers = {f.name: getattr(self, f.name) for f in fields(self)}
        nan = [name for name, v in numbers.items() if isinstance(v, float) and math.isnan(v)]
        if nan:
            raise PolyceptaError(f"{', '.join(nan)}: not a number (NaN)")
        bad_std = [n for n, v in numbers.items() if n.endswith("_std") and not 0 < v < math.inf]
        if bad_std:
            raise PolyceptaError(f"{', '.join(bad_std)}: standard deviations must be finite, > 0")
        if self.cost not in COST_NAMES:
            raise PolyceptaError(f"cost must be one of {', '.join(COST_NAMES)}: {self.cost!r}")
        if self.output_box not in OUTPUT_BOXES_3D:
            raise PolyceptaError(f"output_box must be kalman or detection: {self.output_box!r}")
        if self.low_score > self.high_score:
            raise PolyceptaError(
                f"low_score ({self.low_score}) must not exceed high_score ({self.high_score})"
            )
        if not self.max_track_length > 0:
            raise PolyceptaError("max_track_length must be > 0 (inf: off)")
        if self.dist_gate <= 0 or not 0 <= self.iou_min < 1:
            raise PolyceptaError("dist_gate must be > 0 and iou_min in [0, 1)")
        metres = (self.dist_gate_per_miss, self.dist_gate_per_speed, self.rematch_dist_gate)
        if min(*metres, self.birth_velocity_gate) < 0 or self.birth_velocity_std <= 0:
            raise PolyceptaError(
                "dist_gate_per_miss, dist_gate_per_speed, rematch_dist_gate and "
                "birth_velocity_gate must be >= 0, birth_velocity_std > 0"
            )
        if not -1 <= self.giou_min < 1 or self.giou_reach <= 0:
            raise PolyceptaError("giou_min must be in [-1, 1) and giou_reach > 0")
        if self.min_hits < 1 or self.max_age < 0 or self.tentative_max_age < 0:
            raise PolyceptaError("min_hits must be >= 1, max_age and tentative_max_age >= 0")
        if self.max_age_per_hit < 0 or self.coast_output_frames < 0:
            raise PolyceptaError("max_age_per_hit and coast_output_frames must be >= 0")
        if (
            min(self.min_track_evidence, self.evidence_per_logit, self.evidence_per_missed_frame)
            < 0
        ):
            raise PolyceptaError(
                "min_track_evidence, evidence_per_logit and evidence_per_missed_frame must be >= 0"
            )
        if not 0 <= self.confidence_momentum < 1 or self.measurement_std_per_logit < 0:
            raise PolyceptaError(
                "confidence_momentum must be in [0, 1) and measurement_std_per_logit >= 0"
            )

    @property
    def longest_coast(self) -> int:
        """Frames the most experienced confirmed track may go unmatched before removal."""
        return max(self.max_age, self.max_age_cap) if self.max_age_per_hit else self.max_age

    @property
    def beta_k(self) -> float:
        """The trajectory-cost ceiling of the fusion: the gate in the cost's own units."""
        if self.cost == "dist":
            return self.dist_gate
        return 1.0 - (self.giou_min if self.cost in GIOU_COSTS else self.iou_min)

    def fusion(self) -> FusionConfig:
        """The 2D tracker's :class:`FusionConfig` for this cost: C~_k = min(C_k, beta_k) /
        beta_k, pairs beyond the gate forbidden (motion_gate), one alpha at every rate."""
        return FusionConfig(
            alpha=self.alpha, beta_p=self.beta_p, beta_k=self.beta_k, alpha_high=None
        )
