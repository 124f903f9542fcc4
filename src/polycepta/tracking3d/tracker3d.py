"""Online 3D multi-object tracker: 3D Kalman motion, ByteTrack's two score stages, the paper's
gated fusion with appearance when it is available, and 2D detections as a second sensor.

Tracks live in parallel arrays (means, covariances, ids, counters), so prediction, costs and
updates run once per frame over all tracks. Life cycle: a new track is *tentative* and is
confirmed after ``min_hits`` matched frames (at once in the first frame); a track without a
match for more than ``max_age`` frames (``tentative_max_age`` while tentative; longer for
long-lived tracks with ``max_age_per_hit``) is removed. A confirmed track is reported when a
detection matched it this frame, or while it coasts through a short gap
(``coast_output_frames``), if its confidence (running mean of its detection scores) is high
enough.
Optional cascade pieces (:mod:`.association3d`, all off by default): per-track gates that
grow with missed frames or speed, stage 1 level by level of track age, a looser third stage
for lost confirmed tracks, and a velocity prior for new tracks.
Ids start at 1 per instance (and after :meth:`Tracker3D.reset`) and are never reused.

Host: RobMOT-like motion-only 3D tracking; the appearance term follows section "Integration
into MOT Benchmarks: Adaptive Gated Fusion": gamma_p = 0 where a detection has no usable crop
(no image, projected box outside the image or too small), and the cost is then the
trajectory cost alone.
"""

from __future__ import annotations

import numpy as np

from polycepta.boxes import iou_matrix
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking.cost import FORBIDDEN, fuse_costs
from polycepta.tracking.cue_protocol import AppearanceCue
from polycepta.tracking.cues import NoAppearance
from polycepta.tracking3d.association3d import VELOCITY, age_levels, birth_velocity, gate_reach
from polycepta.tracking3d.boxes import BOX_DIM
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.cost3d import centre_distance, trajectory_cost
from polycepta.tracking3d.frame3d import Frame3D, Output3D
from polycepta.tracking3d.kalman3d import KalmanFilter3D, states_to_boxes

TENTATIVE, CONFIRMED = 0, 1


def _gated(cost: np.ndarray, beta_k: float) -> np.ndarray:
    """C~_k = C_k / beta_k inside the gate, FORBIDDEN beyond (motion-only stages)."""
    return np.where(cost < beta_k, cost / beta_k, FORBIDDEN)


def _widened(cost: np.ndarray, reach: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """Cost rows of tracks ``rows`` divided by their gate factor (None: every gate alike)."""
    return cost if reach is None else cost / reach[rows, None]


class Tracker3D:
    """Online 3D tracker (see the module doc).

    Args:
        config: thresholds and life cycle.
        appearance: an appearance cue of :mod:`polycepta.tracking.cues` fed with crops of the
            projected boxes; None (or NoAppearance): motion only, gamma_p = 0 everywhere.
    """

    # the per-track arrays, row i = track i
    _ARRAYS = tuple("_mean _cov _id _state _hits _last _seen _score _conf _det".split())

    def __init__(
        self, config: Tracker3DConfig | None = None, appearance: AppearanceCue | None = None
    ):
        self.config = config or Tracker3DConfig()
        self.appearance = appearance if appearance is not None else NoAppearance()
        c = self.config
        self.kalman = KalmanFilter3D(
            np.array([c.init_position_std] * 3 + [c.init_yaw_std] + [c.init_size_std] * 3),
            c.init_velocity_std,
            np.array([c.process_position_std] * 3 + [c.process_yaw_std] + [c.process_size_std] * 3),
            c.process_velocity_std,
            np.array(
                [c.measurement_position_std] * 3
                + [c.measurement_yaw_std]
                + [c.measurement_size_std] * 3
            ),
        )
        self.fusion = c.fusion()
        self.reset()

    def reset(self) -> None:
        """Forget every track (and the appearance states); ids start again at 1."""
        self.frame_count = 0
        self._next_id = 1
        self._mean = np.zeros((0, 10))
        self._cov = np.zeros((0, 10, 10))
        self._id = np.zeros(0, np.int64)
        self._state = np.zeros(0, np.int64)
        self._hits = np.zeros(0, np.int64)
        self._last = np.zeros(0, np.int64)  # frame of the last 3D match
        self._seen = np.zeros(0, np.int64)  # frame of the last 3D or 2D match
        self._score = np.zeros(0)
        self._conf = np.zeros(0)  # running mean of the matched detections' scores
        self._det = np.zeros(0, np.int64)  # 3D detection matched this frame, -1 if none
        # last frame's detections that no track took and none started (birth_velocity_gate)
        self._leftover = np.zeros((0, BOX_DIM))
        self.appearance.reset()

    def __len__(self) -> int:
        return len(self._id)

    @property
    def track_boxes(self) -> np.ndarray:
        """(m, 7) current (predicted or updated) boxes of all kept tracks."""
        return states_to_boxes(self._mean)

    def _appearance(self, frame: Frame3D, high: np.ndarray):
        """Embeddings (h, d) and gamma_p (h,) of the high detections."""
        cfg = self.config
        if frame.box2d is None or isinstance(self.appearance, NoAppearance):
            return np.zeros((len(high), 0), np.float32), np.zeros(len(high), bool)
        box2d = frame.box2d[high]
        image = frame.image if self.appearance.needs_image else None
        emb, valid = self.appearance.observe(image, box2d)
        size = box2d[:, 2:] - box2d[:, :2]
        valid = valid & (size[:, 0] >= cfg.min_crop_width) & (size[:, 1] >= cfg.min_crop_height)
        if frame.box2d_valid is not None:
            valid &= frame.box2d_valid[high]
        return emb, valid

    def _cost(self, track_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
        c = self.config
        return trajectory_cost(c.cost, track_boxes, det_boxes, c.giou_reach, c.giou_min)

    def _match_fused(self, track_boxes, boxes, high, det_emb, det_valid, reach, missed):
        """Stage 1: tracks vs the high detections with the fused cost C_fuse, all at once or
        level by level of missed frames (``match_by_age``); ``reach`` (m,) widens each
        track's gate (dividing its cost by it keeps one normalisation for the fusion).
        -> matched track rows (k,), their positions in high (k,), unmatched rows, unmatched
        positions (boolean masks, not set operations: this runs every frame)."""
        free = np.arange(len(high))
        any_valid = det_valid.any()  # never with NoAppearance: skip the cue lookups
        tracks, dets = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for rows in age_levels(missed, self.config.match_by_age):
            if len(free) == 0:
                break
            cost_k = _widened(self._cost(track_boxes[rows], boxes[high[free]]), reach, rows)
            sim = np.zeros_like(cost_k)
            exists = np.zeros(len(rows), bool)
            if len(rows) and any_valid and det_valid[free].any():
                pair_sim, exists = self.appearance.similarity(self._id[rows], det_emb[free])
                if exists.any():
                    sim = pair_sim
            motion_valid = np.ones(len(rows), bool)  # a Kalman estimate always exists here
            fused = fuse_costs(cost_k, sim, motion_valid, det_valid[free], exists, self.fusion)
            found, _, _ = linear_assignment(fused, self.config.match_thresh)
            tracks.append(rows[found[:, 0]])
            dets.append(free[found[:, 1]])
            left = np.ones(len(free), bool)
            left[found[:, 1]] = False
            free = free[left]
        t, d = np.concatenate(tracks), np.concatenate(dets)
        unmatched = np.ones(len(self._id), bool)
        unmatched[t] = False
        return t, d, np.flatnonzero(unmatched), free

    def _match_low(self, track_boxes, rows, boxes, low, now, reach):
        """Stage 2: tracks matched last frame but not in stage 1 vs the low detections."""
        rows = rows[self._last[rows] == now - 1]
        cost = _widened(self._cost(track_boxes[rows], boxes[low]), reach, rows)
        matches, _, _ = linear_assignment(
            _gated(cost, self.config.beta_k), self.config.match_thresh
        )
        return rows[matches[:, 0]], low[matches[:, 1]]

    def _rematch(self, track_boxes, rows, t2, boxes, high, free):
        """The cascade round for lost tracks (``rematch_dist_gate``): confirmed tracks left
        by stage 1 (``rows``) and stage 2 (which took ``t2``) vs the high detections left,
        centre distance below the looser gate.
        -> (matched rows, their positions in high, positions still free)."""
        gate = self.config.rematch_dist_gate
        none = np.zeros(0, np.int64)
        if gate <= 0 or len(free) == 0:
            return none, none, free
        rows = rows[(self._state[rows] == CONFIRMED) & ~np.isin(rows, t2)]
        if len(rows) == 0:
            return none, none, free
        cost = _gated(centre_distance(track_boxes[rows], boxes[high[free]]), gate)
        found, _, _ = linear_assignment(cost, self.config.match_thresh)
        return rows[found[:, 0]], free[found[:, 1]], np.delete(free, found[:, 1])

    def _keep_alive(self, frame: Frame3D, unmatched: np.ndarray, now: int) -> np.ndarray:
        """Second setting: confirmed unmatched tracks vs free 2D boxes; (m, 4) kept 2D boxes
        (NaN rows for tracks not kept)."""
        kept = np.full((len(self._id), 4), np.nan)
        f2 = self.config.fusion2d
        if not f2.keep_alive or frame.free_2d is None or frame.view is None:
            return kept
        rows = unmatched[self._state[unmatched] == CONFIRMED]
        if len(rows) == 0 or len(frame.free_2d) == 0:
            return kept
        projected, valid = frame.view.to_image(states_to_boxes(self._mean[rows]))
        cost = 1.0 - iou_matrix(projected, frame.free_2d)
        cost[~valid] = FORBIDDEN
        matches, _, _ = linear_assignment(cost, 1.0 - f2.keep_alive_iou)
        hit = rows[matches[:, 0]]
        self._seen[hit] = now
        kept[hit] = frame.free_2d[matches[:, 1]]
        return kept

    def update(self, frame: Frame3D) -> Output3D:
        """Advance one frame (see :class:`Frame3D`); returns the confirmed tracks matched now."""
        cfg = self.config
        boxes = np.asarray(frame.boxes, dtype=np.float64).reshape(-1, BOX_DIM)
        scores = np.asarray(frame.scores, dtype=np.float64).reshape(-1)
        self.frame_count += 1
        now = self.frame_count
        usable = np.isfinite(boxes).all(axis=1) & np.isfinite(scores)
        if len(self._id):
            self._mean, self._cov = self.kalman.predict(self._mean, self._cov)
        track_boxes = states_to_boxes(self._mean)

        is_high = scores > cfg.high_score
        if frame.confirmed is not None and cfg.fusion2d.confirmed_is_high:
            is_high |= np.asarray(frame.confirmed, bool)
        high = np.flatnonzero(usable & is_high)
        low = np.flatnonzero(usable & ~is_high & (scores > cfg.low_score))
        det_emb, det_valid = self._appearance(frame, high)

        missed = now - 1 - self._last  # frames each track went unmatched before this one
        reach = gate_reach(cfg, self._mean, missed)
        t1, h1, u_tracks, u_high = self._match_fused(
            track_boxes, boxes, high, det_emb, det_valid, reach, missed
        )
        t2, d2 = self._match_low(track_boxes, u_tracks, boxes, low, now, reach)
        t3, h3, u_high = self._rematch(track_boxes, u_tracks, t2, boxes, high, u_high)
        matched = np.concatenate([t1, t2, t3])
        matched_det = np.concatenate([high[h1], d2, high[h3]])
        t_high, h_high = np.concatenate([t1, t3]), np.concatenate([h1, h3])  # for the cue

        self._det = np.full(len(self._id), -1, np.int64)
        if len(matched):
            matched_scores = scores[matched_det]
            self._mean[matched], self._cov[matched] = self.kalman.update(
                self._mean[matched],
                self._cov[matched],
                boxes[matched_det],
                self._measurement_scale(matched_scores),
            )
            self._hits[matched] += 1
            self._last[matched] = self._seen[matched] = now
            self._score[matched] = matched_scores
            m = cfg.confidence_momentum
            self._conf[matched] = m * self._conf[matched] + (1 - m) * matched_scores
            self._det[matched] = matched_det
        self._state[self._hits >= cfg.min_hits] = CONFIRMED
        self.appearance.on_matched(self._id[t_high], det_emb[h_high], det_valid[h_high])
        left = np.ones(len(self._id), bool)  # a mask, not setdiff1d: this runs every frame
        left[matched] = False
        unmatched = np.flatnonzero(left)
        kept = self._keep_alive(frame, unmatched, now)
        confirm_box = frame.confirm_box if cfg.fusion2d.output_confirming_box else None
        if confirm_box is not None:
            kept[matched] = confirm_box[matched_det]  # NaN where none confirmed

        removed = now - self._seen > self._age_limit()
        self._drop(removed)
        kept = kept[~removed]

        starts = scores >= cfg.new_track_score
        if frame.confirmed is not None and cfg.fusion2d.confirmed_starts_tracks:
            starts |= np.asarray(frame.confirmed, bool)
        new = u_high[starts[high[u_high]]]
        n_old = len(self._id)
        self._start_tracks(boxes, scores, high[new], now)
        if cfg.birth_velocity_gate > 0:
            taken = np.zeros(len(boxes), bool)
            taken[np.concatenate([matched_det, high[new]])] = True
            self._leftover = boxes[usable & (scores > cfg.low_score) & ~taken]
        self.appearance.on_new(self._id[n_old:], det_emb[new], det_valid[new])
        born = np.full((len(new), 4), np.nan) if confirm_box is None else confirm_box[high[new]]
        kept = np.concatenate([kept, born])
        return self._output(boxes, kept, now, frame.confirmed)

    def _measurement_scale(self, scores: np.ndarray) -> np.ndarray | None:
        """Measurement std factor per matched detection: 1 at or above ``high_score``, larger
        the further below it a detection scores (``measurement_std_per_logit``)."""
        slope = self.config.measurement_std_per_logit
        if slope == 0:
            return None
        return 1.0 + slope * np.maximum(self.config.high_score - scores, 0.0)

    def _age_limit(self) -> np.ndarray:
        """(m,) frames each track may go unmatched: ``tentative_max_age`` while tentative;
        ``max_age`` plus ``max_age_per_hit`` per matched frame (capped) once confirmed."""
        c = self.config
        grown = c.max_age + np.floor(c.max_age_per_hit * self._hits)
        confirmed = np.minimum(grown, c.longest_coast)
        return np.where(self._state == CONFIRMED, confirmed, c.tentative_max_age)

    def _start_tracks(self, boxes, scores, det_idx, now) -> None:
        k = len(det_idx)
        if k == 0:
            return
        mean, cov = self.kalman.initiate(boxes[det_idx])
        velocity, prior = birth_velocity(
            boxes[det_idx], self._leftover, self.config.birth_velocity_gate
        )
        mean[prior, VELOCITY] = velocity[prior]
        cov[prior, VELOCITY, VELOCITY] = np.eye(3) * self.config.birth_velocity_std**2
        first = now == 1 and self.config.confirm_on_first_frame
        confirmed = self.config.min_hits <= 1 or first
        self._mean = np.concatenate([self._mean, mean])
        self._cov = np.concatenate([self._cov, cov])
        self._id = np.concatenate([self._id, np.arange(self._next_id, self._next_id + k)])
        self._next_id += k
        self._state = np.concatenate([self._state, np.full(k, int(confirmed), np.int64)])
        self._hits = np.concatenate([self._hits, np.ones(k, np.int64)])
        self._last = np.concatenate([self._last, np.full(k, now, np.int64)])
        self._seen = np.concatenate([self._seen, np.full(k, now, np.int64)])
        self._score = np.concatenate([self._score, scores[det_idx]])
        self._conf = np.concatenate([self._conf, scores[det_idx]])
        self._det = np.concatenate([self._det, det_idx])

    def _drop(self, removed: np.ndarray) -> None:
        if not removed.any():
            return
        self.appearance.on_removed(self._id[removed])
        for name in self._ARRAYS:
            setattr(self, name, getattr(self, name)[~removed])

    def _output(self, boxes, kept, now: int, confirmed=None) -> Output3D:
        """Confirmed, confident tracks matched now by a 3D detection, kept by a 2D one (when
        ``fusion2d.output_kept``) or coasting through a short gap; kept (m, 4) holds the
        keeping 2D boxes (NaN: none), confirmed the frame's (n,) flags or None."""
        c = self.config
        by_3d = self._last == now
        by_2d = ~np.isnan(kept[:, 0]) & c.fusion2d.output_kept
        coasting = (now - self._last <= c.coast_output_frames) & (
            self._conf >= c.coast_min_confidence
        )
        reported = (self._state == CONFIRMED) & (self._conf >= c.output_min_confidence)
        shown = np.flatnonzero(reported & (by_3d | by_2d | coasting))
        shown = shown[np.argsort(self._id[shown], kind="stable")]
        det = np.where(by_3d[shown], self._det[shown], -1)
        out_boxes = states_to_boxes(self._mean[shown])
        if self.config.output_box == "detection":
            out_boxes[det >= 0] = boxes[det[det >= 0]]
        camera = None
        if confirmed is not None:
            camera = np.zeros(len(det), bool)
            camera[det >= 0] = np.asarray(confirmed, bool)[det[det >= 0]]
        return Output3D(
            self._id[shown].copy(), out_boxes, self._score[shown].copy(), det, kept[shown], camera
        )
