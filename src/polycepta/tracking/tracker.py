"""ByteTrack-style online tracker with the paper's gated appearance fusion in its first stage.

Tracks live in parallel arrays (Kalman means and covariances, ids, life-cycle states, ...), so
prediction, cost matrices and Kalman updates run once per frame over all tracks at once.

Life cycle: a new track is *tentative*; it becomes *tracked* (confirmed) after ``min_hits``
matched frames, or at once in the tracker's first frame; a tentative track missed once is
removed. A tracked track that is not matched becomes *lost*: it keeps being predicted and can be
re-found in stage 1 for ``max_age`` frames, then is removed. Ids start at 1 for each tracker
instance (and after :meth:`Tracker.reset`) and are never reused.
"""

from __future__ import annotations

import numpy as np

from polycepta.tracking.association import match_confirmed, match_iou
from polycepta.tracking.calibration import SimilarityCalibration
from polycepta.tracking.camera_motion import CameraMotion, SparseFlowMotion, warp_states
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.cost import clear_by_motion, iou_matrix
from polycepta.tracking.cue_protocol import AppearanceCue
from polycepta.tracking.cues import NoAppearance
from polycepta.tracking.frame import (
    STAGE_LOW,
    STAGE_UNCONFIRMED,
    Association,
    FrameContext,
    FrameDetections,
    FrameTracks,
)
from polycepta.tracking.kalman import KalmanFilter, xyah_to_xyxy, xyxy_to_xyah
from polycepta.tracking.lifecycle import LOST, TENTATIVE, TRACKED
from polycepta.tracking.observation import observation_context
from polycepta.tracking.pair_scorer import load_pair_scorer

# Output columns of Tracker.update (the class column only when the input has one).
COL_BOX = slice(0, 4)
COL_TRACK_ID = 4
COL_SCORE = 5
COL_CLASS = 6  # only in (k, 8) output

_VELOCITY_H = 7  # index of the height velocity in the Kalman state
_NEVER_SEEN = np.iinfo(np.int64).min // 2  # _seen of a track no crop has taught yet


class Tracker:
    """Online multi-object tracker (ByteTrack's two-stage association, Kalman motion).

    Args:
        config: thresholds and life-cycle settings.
        appearance: an appearance cue (see :mod:`polycepta.tracking.cues`); None: motion only.
        frame_rate: frames per second, to turn ``config.buffer_seconds`` into frames.
    """

    def __init__(
        self,
        config: TrackerConfig | None = None,
        appearance: AppearanceCue | None = None,
        frame_rate: float = 30.0,
        camera_motion: CameraMotion | None = None,
    ):
        self.config = config or TrackerConfig()
        self.appearance = appearance if appearance is not None else NoAppearance()
        if camera_motion is None and self.config.camera_motion != "none":
            camera_motion = SparseFlowMotion()
        self.camera_motion = camera_motion
        calibrated = self.config.fusion.calibrate or self.config.reidentify_chi2 is not None
        self.calibration = SimilarityCalibration() if calibrated else None
        self.kalman = KalmanFilter(self.config.std_weight_position, self.config.std_weight_velocity)
        learned = self.config.fusion.rule == "learned"
        self.pair_scorer = load_pair_scorer(self.config.fusion.pair_scorer) if learned else None
        # Called with (frame, track ids (m,), their last observed boxes (m, 4), the frames of
        # those boxes (m,), detection boxes (n, 4), PairEvidence) at every stage-1 match, to
        # collect the pairs a pair scorer learns from (bench/pair_scorer.py); None: off.
        self.pair_log = None
        self.reset(frame_rate)

    def reset(self, frame_rate: float | None = None) -> None:
        """Forget every track (and the appearance cue's states); ids start again at 1."""
        if frame_rate is not None:
            self.frame_rate = float(frame_rate)
        self.max_age = self.config.max_age_frames(self.frame_rate, self.appearance.recognises)
        self.fusion = self.config.fusion.at_frame_rate(self.frame_rate)
        self.frame_count = 0
        self._next_id = 1
        self._mean = np.zeros((0, 8))
        self._cov = np.zeros((0, 8, 8))
        self._observed = np.zeros((0, 4))  # box of its last matched detection
        self._id = np.zeros(0, np.int64)
        self._state = np.zeros(0, np.int64)
        self._hits = np.zeros(0, np.int64)
        self._last = np.zeros(0, np.int64)  # frame of its last match
        self._seen = np.zeros(0, np.int64)  # frame its appearance was last given a crop
        self._score = np.zeros(0)  # score of its last matched detection
        self._cls = np.zeros(0, np.int64)
        self._det = np.zeros(0, np.int64)  # detection matched this frame, -1 if none
        self.last_association = Association.empty()
        self.appearance.reset()
        if self.camera_motion is not None:
            self.camera_motion.reset()
        if self.calibration is not None:
            self.calibration.reset()

    @property
    def needs_image(self) -> bool:
        """Whether :meth:`step` needs every frame's image (appearance crops or camera motion);
        camera motion needs it even in frames without detections."""
        return self.appearance.needs_image or self.needs_every_image

    @property
    def needs_every_image(self) -> bool:
        return self.camera_motion is not None and self.camera_motion.needs_image

    def __len__(self) -> int:
        """Number of tracks kept (tentative, tracked and lost)."""
        return len(self._id)

    @property
    def track_ids(self) -> np.ndarray:
        """(m,) ids of all kept tracks."""
        return self._id.copy()

    @property
    def track_states(self) -> np.ndarray:
        """(m,) TENTATIVE / TRACKED / LOST of all kept tracks."""
        return self._state.copy()

    def update(
        self,
        detections: np.ndarray,
        frame: np.ndarray | None = None,
        frame_scale: float = 1.0,
        frame_index: int | None = None,
    ) -> np.ndarray:
        """Advance one frame, on rows: :meth:`step` for callers that hold arrays.

        Args:
            detections: (n, 5) x1, y1, x2, y2, score or (n, 6) with a class column (see
                :class:`~polycepta.tracking.frame.FrameDetections`).
            frame, frame_scale, frame_index: as for :meth:`step`.

        Returns:
            (k, 7) ``x1, y1, x2, y2, track_id, score, det_index`` or, when the input has a class
            column, (k, 8) ``x1, y1, x2, y2, track_id, score, class, det_index``
            (:meth:`FrameTracks.rows`).
        """
        detections = FrameDetections.from_rows(detections)
        return self.step(detections, frame, frame_scale, frame_index).rows()

    def step(
        self,
        detections: FrameDetections,
        frame: np.ndarray | None = None,
        frame_scale: float = 1.0,
        frame_index: int | None = None,
    ) -> FrameTracks:
        """Advance one frame.

        Args:
            detections: the frame's boxes, scores in [0, 1] and optional classes.
            frame: (H, W, 3) uint8 RGB image, needed only when the appearance cue embeds crops.
            frame_scale: the frame's size over the size the boxes are given in (0.5 for a frame
                decoded at half size); crops are cut at the boxes times this.
            frame_index: the sequence's frame number, for an embedder that looks up
                embeddings computed beforehand (the embedding cache); None: the count of
                frames since the last reset (1 for the first), right for a sequence fed whole.

        Returns:
            The confirmed tracks matched in this frame, sorted by track id, with integer ids
            and detection indices (:class:`~polycepta.tracking.frame.FrameTracks`).
        """
        cfg = self.config
        ctx, low = self._prepare(detections, frame, frame_scale, frame_index)
        high = ctx.high
        t1, pos1, rest, high_left, rec1 = match_confirmed(self, ctx)
        tracked_rest = rest[self._state[rest] == TRACKED]
        never_seen = np.zeros(len(low), dtype=bool)
        t2, pos2, now_lost, _, rec2 = match_iou(
            self, STAGE_LOW, ctx, tracked_rest, low, False, cfg.match_thresh_low, never_seen
        )
        tentative = np.flatnonzero(self._state == TENTATIVE)
        t3, pos3, unconfirmed_missed, u_left, rec3 = match_iou(
            self,
            STAGE_UNCONFIRMED,
            ctx,
            tentative,
            high[high_left],
            True,
            cfg.match_thresh_unconfirmed,
            ctx.det_valid[high_left],
        )
        pos3 = high_left[pos3]  # positions in `high`
        matched_det = np.concatenate([high[pos1], low[pos2], high[pos3]])
        self._apply_matches(ctx, (t1, t2, t3), matched_det, now_lost)
        taught = self._update_appearances(
            ctx, np.concatenate([t1, t3]), np.concatenate([pos1, pos3])
        )
        # The records say which matches taught the appearance (overlapped crops may not).
        rec1, rec3 = (*rec1[:-1], taught[: len(t1)]), (*rec3[:-1], taught[len(t1) :])
        removed = np.zeros(len(self._id), dtype=bool)
        removed[unconfirmed_missed] = True
        removed = self._start_from(ctx, high_left[u_left], removed)
        removed |= (self._state == LOST) & (ctx.now - self._last > self.max_age)
        self._drop(removed)
        self.last_association = Association(
            *(np.concatenate(cols) for cols in zip(rec1, rec2, rec3, strict=True))
        )
        return self._output(ctx.boxes, detections.classes is not None, ctx.now)

    def _prepare(self, detections: FrameDetections, frame, frame_scale, frame_index=None):
        """Predict every track and embed the high-score detections: the frame's context and
        the low-score detections (l,)."""
        cfg = self.config
        boxes, scores = detections.boxes, detections.scores
        self.frame_count += 1
        now = self.frame_count
        usable = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        # A NaN or infinite box or score would poison the Kalman state and the cost matrices.
        usable &= np.isfinite(boxes).all(axis=1) & np.isfinite(scores)
        if len(self._id):
            # ByteTrack: a lost track's height velocity is zeroed so its box does not keep
            # growing or shrinking while unobserved.
            self._mean[self._state == LOST, _VELOCITY_H] = 0.0
            self._mean, self._cov = self.kalman.predict(self._mean, self._cov)
        if self.camera_motion is not None:
            affine = self.camera_motion.estimate(frame, frame_scale, boxes[usable])
            self._mean, self._cov = warp_states(self._mean, self._cov, affine)
        track_boxes = xyah_to_xyxy(self._mean)
        high = np.flatnonzero(usable & (scores > cfg.high_thresh))
        low = np.flatnonzero(usable & (scores > cfg.low_thresh) & (scores <= cfg.high_thresh))
        # Only high-score detections are embedded: low-score ones are mostly occluded, and
        # ByteTrack-family trackers with ReID (BoT-SORT) do not update features from them.
        iou_high = iou_matrix(track_boxes, boxes[high])  # (m, h): stage 1 and _observe
        index = now if frame_index is None else frame_index
        det_emb, det_valid = self._observe(frame, frame_scale, iou_high, boxes[high], now, index)
        size = boxes[high, 2:] - boxes[high, :2]
        det_valid = det_valid & (size[:, 0] >= cfg.min_crop_width)
        det_valid &= size[:, 1] >= cfg.min_crop_height
        cls = detections.class_or_unknown()
        ctx = FrameContext(now, track_boxes, iou_high, boxes, scores, cls, high, det_emb, det_valid)
        return ctx, low

    def _apply_matches(self, ctx: FrameContext, stages, matched_det, now_lost) -> None:
        """Kalman update and bookkeeping of every match at once; stages: the matched track
        rows of stages 1, 2 and 3; matched_det: their detections, in that order."""
        t1, t2, t3 = stages
        matched = np.concatenate(stages)
        self._det = np.full(len(self._id), -1, np.int64)
        if len(matched):
            self._mean[matched], self._cov[matched] = self.kalman.update(
                self._mean[matched], self._cov[matched], xyxy_to_xyah(ctx.boxes[matched_det])
            )
            self._hits[matched] += 1
            self._last[matched] = ctx.now
            self._observed[matched] = ctx.boxes[matched_det]
            self._score[matched] = ctx.scores[matched_det]
            self._det[matched] = matched_det
        self._state[np.concatenate([t1, t2])] = TRACKED
        self._state[t3[self._hits[t3] >= self.config.min_hits]] = TRACKED
        self._state[now_lost] = LOST

    def _update_appearances(self, ctx: FrameContext, tracks, positions) -> np.ndarray:
        """The cue learns the crops of the high-score matches (track rows, positions in high);
        returns which crops taught it (k,) bool."""
        valid = ctx.det_valid[positions]
        if self.config.learn_max_overlap is not None and len(positions):
            valid = valid & ~self._overlapped(ctx, positions, self.config.learn_max_overlap)
        context = self._observation_context(ctx, tracks, positions)
        self.appearance.on_matched(self._id[tracks], ctx.det_emb[positions], valid, context=context)
        self._seen[tracks[valid]] = ctx.now
        return valid

    def _observation_context(self, ctx: FrameContext, tracks, positions):
        """What the cue's update may weigh each crop by (score, cover, shape, motion, age),
        or None for a cue that reads none of it."""
        if not self.appearance.reads_context:
            return None
        rows, seconds = ctx.high[positions], (ctx.now - self._seen[tracks]) / self.frame_rate
        return observation_context(
            ctx.boxes, ctx.scores, rows, ctx.track_boxes[tracks], seconds, self.config.high_thresh
        )

    @staticmethod
    def _overlapped(ctx: FrameContext, positions: np.ndarray, max_iou: float) -> np.ndarray:
        """(k,) bool: which high detections (positions in high) overlap another detection of
        the frame at IoU > max_iou."""
        iou = iou_matrix(ctx.boxes[ctx.high[positions]], ctx.boxes)  # (k, all)
        iou[np.arange(len(positions)), ctx.high[positions]] = 0.0  # not with itself
        return (iou > max_iou).any(axis=1)

    def _start_from(self, ctx: FrameContext, unmatched, removed: np.ndarray) -> np.ndarray:
        """Stage 4: new tracks from the unmatched high-score detections (positions in high)
        scoring at least new_track_thresh; returns ``removed`` grown to the new rows."""
        new_pos = unmatched[ctx.scores[ctx.high[unmatched]] >= self.config.new_track_thresh]
        n_old = len(self._id)
        self._start_tracks(ctx.boxes, ctx.scores, ctx.cls, ctx.high[new_pos], ctx.now)
        self.appearance.on_new(self._id[n_old:], ctx.det_emb[new_pos], ctx.det_valid[new_pos])
        self._seen[n_old:][~ctx.det_valid[new_pos]] = _NEVER_SEEN  # no crop yet: stale
        return np.concatenate([removed, np.zeros(len(new_pos), dtype=bool)])

    def _start_tracks(self, boxes, scores, cls, det_idx: np.ndarray, now: int) -> None:
        k = len(det_idx)
        if k == 0:
            return
        mean, cov = self.kalman.initiate(xyxy_to_xyah(boxes[det_idx]))
        confirmed = self.config.min_hits <= 1 or (now == 1 and self.config.confirm_on_first_frame)
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        self._mean = np.concatenate([self._mean, mean])
        self._cov = np.concatenate([self._cov, cov])
        self._observed = np.concatenate([self._observed, boxes[det_idx]])
        self._id = np.concatenate([self._id, ids])
        self._state = np.concatenate([self._state, np.full(k, TRACKED if confirmed else TENTATIVE)])
        self._hits = np.concatenate([self._hits, np.ones(k, np.int64)])
        self._last = np.concatenate([self._last, np.full(k, now, np.int64)])
        self._seen = np.concatenate([self._seen, np.full(k, now, np.int64)])
        self._score = np.concatenate([self._score, scores[det_idx]])
        self._cls = np.concatenate([self._cls, cls[det_idx]])
        self._det = np.concatenate([self._det, det_idx])

    def _drop(self, removed: np.ndarray) -> None:
        if not removed.any():
            return
        self.appearance.on_removed(self._id[removed])
        keep = ~removed
        for name in (
            "_mean",
            "_cov",
            "_observed",
            "_id",
            "_state",
            "_hits",
            "_last",
            "_seen",
            "_score",
            "_cls",
            "_det",
        ):
            setattr(self, name, getattr(self, name)[keep])

    def _observe(self, frame, frame_scale, iou_high, det_boxes, now, frame_index):
        """Embeddings (n, d) and validity (n,) of the high detections: all of them, or with
        ``embed_when_clear`` off only those whose match motion alone does not settle."""
        cfg = self.config
        embed = np.ones(len(det_boxes), dtype=bool)
        if not cfg.embed_when_clear:
            stale = now - self._seen >= cfg.refresh_frames
            embed = ~clear_by_motion(iou_high, stale, cfg.clear_iou, cfg.apart_iou)
        # Precomputed embeddings (no image) skip the same crops, so that a sweep over the
        # embedding cache tracks exactly as the live pipeline does.
        frame, scale = (frame, frame_scale) if self.appearance.needs_image else (None, 1.0)
        if embed.all():
            return self.appearance.observe(frame, det_boxes * scale, frame_index)
        emb, valid = self.appearance.observe(frame, det_boxes[embed] * scale, frame_index)
        det_emb = np.zeros((len(det_boxes), emb.shape[1]), np.float32)
        det_valid = np.zeros(len(det_boxes), dtype=bool)
        det_emb[embed], det_valid[embed] = emb, valid
        return det_emb, det_valid

    def _output(self, boxes: np.ndarray, has_cls: bool, now: int) -> FrameTracks:
        shown = np.flatnonzero((self._state == TRACKED) & (self._last == now))
        shown = shown[np.argsort(self._id[shown], kind="stable")]
        det = self._det[shown]
        if self.config.output_box == "detection":
            out_boxes = boxes[det]
        else:
            out_boxes = xyah_to_xyxy(self._mean[shown])
        classes = self._cls[shown] if has_cls else None
        return FrameTracks(out_boxes, self._id[shown], self._score[shown], classes, det)
