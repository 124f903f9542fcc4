"""Fit the ``learned`` association rule's pair scorer on pairs the tracker meets.

    python bench/pair_scorer.py collect --split train --out DIR [--point JSON]
    python bench/pair_scorer.py fit DIR/pairs_train.npz --out scorer.json [--leave-out SEQ]
    python bench/pair_scorer.py loso --out DIR [--point JSON] [--rounds 2]

``collect`` runs the tracker (``--point``: a tune_tracker grid point, default the defaults)
over the training halves (or the full sequences) and records, at every stage-1 match, each
(track, detection) pair the motion gate leaves open with its features
(:func:`polycepta.tracking.pair_scorer.pair_features`) and a label: 1 when the track's last
measured box and the detection cover the same ground-truth person (IoU >= 0.5, matched one to
one per frame), 0 when they cover different people or the detection covers nobody; pairs of a
track born on no one, or of a detection on a distractor, are left out. ``fit`` fits the
logistic regression (L2, standardised features). ``loso`` collects on the full sequences,
fits once per main sequence left out (on every other sequence, the MOT16 cuts included), and
scores the left-out sequence with that scorer; with ``--rounds 2`` the second round collects
under the learned rule itself (the pairs the learned tracker meets) and refits on both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment, minimize

from paths import data_root
from polycepta.boxes import iou_matrix
from polycepta.io.mot import ScoreRule, apply_score_rule, auto_score_rule, load_sequence
from polycepta.tracking.build import build_tracker
from polycepta.tracking.fusion import pair_inputs, pair_mask
from polycepta.tracking.pair_scorer import FEATURES, PairScorer, pair_features
from polycepta.tracking.sequence import track_sequence
from tune_tracker import MAIN_SEQUENCES, PointScorer, config_of, halves

LABEL_IOU = 0.5  # a box covers a person at this IoU (MOTChallenge's detection criterion)
NOBODY, IGNORED = -1, -2  # ground-truth ids of a box on no one / on a distractor
L2 = 1e-3  # ridge on the standardised coefficients, per pair


def person_lookup(gt):
    """frame -> (ids (g,), boxes (g, 4), distractor boxes (q, 4)) of the ground truth."""
    keep = (gt.score > 0) & np.isin(gt.cls, (1, -1))
    frames = {}
    for f in np.unique(gt.frame):
        at = gt.frame == f
        frames[int(f)] = (gt.track_id[at & keep], gt.box[at & keep], gt.box[at & ~keep])
    return frames


def identify(frames, frame: int, boxes: np.ndarray) -> np.ndarray:
    """(k,) ground-truth id each box covers (one to one, IoU >= 0.5), NOBODY or IGNORED."""
    out = np.full(len(boxes), NOBODY, np.int64)
    if frame not in frames or len(boxes) == 0:
        return out
    ids, people, distractors = frames[frame]
    if len(people):
        iou = iou_matrix(boxes, people)
        rows, cols = linear_sum_assignment(-iou)
        good = iou[rows, cols] >= LABEL_IOU
        out[rows[good]] = ids[cols[good]]
    if len(distractors):
        on_distractor = iou_matrix(boxes, distractors).max(axis=1) >= LABEL_IOU
        out[(out == NOBODY) & on_distractor] = IGNORED
    return out


class PairCollector:
    """A ``Tracker.pair_log``: the open pairs of every stage-1 match, with labels."""

    def __init__(self, gt):
        self.frames = person_lookup(gt)
        self.features, self.labels, self.groups = [], [], []

    def __call__(self, frame, track_ids, observed, observed_frame, det_boxes, evidence):
        m, n = evidence.iou.shape
        if m == 0 or n == 0:
            return
        who = np.array(
            [
                identify(self.frames, int(f), box[None])[0]
                for f, box in zip(observed_frame, observed, strict=False)
            ]
        )
        what = identify(self.frames, int(frame), det_boxes)
        gamma_k = pair_mask(evidence.motion_valid, m, n)
        open_pair = ~(gamma_k & (evidence.iou <= 0.0))
        known = (who >= 0)[:, None] & (what != IGNORED)[None, :]
        use = open_pair & known
        if not use.any():
            return
        features = pair_features(pair_inputs(evidence))
        self.features.append(features[use])
        self.labels.append((who[:, None] == what[None, :])[use])
        rows, _ = np.nonzero(use)
        self.groups.append(np.stack([np.full(len(rows), frame), track_ids[rows]], axis=1))

    def arrays(self):
        if not self.features:
            return np.zeros((0, len(FEATURES))), np.zeros(0, bool), np.zeros((0, 2), np.int64)
        return (
            np.concatenate(self.features),
            np.concatenate(self.labels),
            np.concatenate(self.groups),
        )


def collect(folders, point: dict, scorer: PointScorer) -> dict[str, tuple]:
    """sequence name -> (features (N, F), labels (N,), groups (N, 2) frame and track id)."""
    config, options = config_of(point)
    raws = [load_sequence(f, with_gt=True, score_rule=None) for f in folders]
    if options.cue == "none":
        pres = [None] * len(raws)
    else:
        pres = scorer.embedders_for(options)
    out = {}
    for raw, pre in zip(raws, pres, strict=True):
        rule = point.get("score_rule", "auto")
        rule = auto_score_rule(raw.det.score) if rule == "auto" else ScoreRule(**rule)
        seq = dataclasses.replace(raw, det=apply_score_rule(raw.det, rule))
        tracker = build_tracker(config, options, seq.info.frame_rate, embedder=pre)
        collector = PairCollector(seq.gt)
        tracker.pair_log = collector
        track_sequence(seq, tracker, progress=False)
        out[seq.info.name] = (*collector.arrays(), np.array([seq.info.frame_rate]))
        y = out[seq.info.name][1]
        print(f"  {seq.info.name}: {len(y)} pairs, {int(y.sum())} positive", flush=True)
    return out


def fit(features: np.ndarray, labels: np.ndarray, provenance: str) -> PairScorer:
    """L2-regularised logistic regression on standardised features (scipy L-BFGS)."""
    mean = features.mean(axis=0)
    scale = features.std(axis=0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    z = (features - mean) / scale
    y = labels.astype(np.float64)
    w = np.ones_like(y)

    def loss(theta):
        logit = z @ theta[:-1] + theta[-1]
        nll = np.logaddexp(0.0, logit) - y * logit
        p = 1.0 / (1.0 + np.exp(-logit))
        grad_logit = w * (p - y)
        value = (w * nll).mean() + L2 * (theta[:-1] ** 2).sum()
        grad = np.append(z.T @ grad_logit / len(y) + 2 * L2 * theta[:-1], grad_logit.mean())
        return value, grad

    theta = minimize(loss, np.zeros(z.shape[1] + 1), jac=True, method="L-BFGS-B").x
    return PairScorer(
        weights=tuple(float(v) for v in theta[:-1]),
        bias=float(theta[-1]),
        mean=tuple(float(v) for v in mean),
        scale=tuple(float(v) for v in scale),
        provenance=provenance,
    )


PARTS = ("x", "y", "g", "fps")  # features, labels, (frame, track id), frame rate (1,)


def save_pairs(path: Path, pairs: dict[str, tuple]) -> None:
    arrays = {
        f"{name}/{part}": a for name, v in pairs.items() for part, a in zip(PARTS, v, strict=True)
    }
    np.savez_compressed(path, **arrays)


def load_pairs(path: Path) -> dict[str, tuple]:
    """sequence -> (features (N, F), labels (N,), groups (N, 2), frame rate (1,))."""
    data = np.load(path)
    names = sorted({k.rsplit("/", 1)[0] for k in data.files})
    return {n: tuple(data[f"{n}/{part}"] for part in PARTS) for n in names}


def fit_on(pairs: dict[str, tuple], leave_out: set[str], provenance: str) -> PairScorer:
    names = [n for n in pairs if n not in leave_out]
    x = np.concatenate([pairs[n][0] for n in names])
    y = np.concatenate([pairs[n][1] for n in names])
    return fit(x, y, f"{provenance}; sequences: {', '.join(names)}")


def describe(scorer: PairScorer) -> str:
    lines = [f"  {n:38s} {w:+.3f}" for n, w in zip(FEATURES, scorer.weights, strict=True)]
    return "\n".join([*lines, f"  {'bias':38s} {scorer.bias:+.3f}"])


def learned_point(point: dict, path: Path) -> dict:
    return {**point, "rule": "learned", "pair_scorer": str(path)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="record labelled pairs over a split")
    c.add_argument("--split", choices=("train", "val", "full"), default="train")
    f = sub.add_parser("fit", help="fit a scorer on collected pairs")
    f.add_argument("pairs", type=Path)
    f.add_argument("--leave-out", action="append", default=[])
    f.add_argument("--provenance", default="", help="what the scorer was fitted on, in words")
    loso = sub.add_parser("loso", help="leave one main sequence out: collect, fit, score")
    loso.add_argument("--rounds", type=int, default=1, choices=(1, 2))
    for p in (c, f, loso):
        p.add_argument("--out", type=Path, required=True)
    for p in (c, loso):
        p.add_argument("--point", type=json.loads, default={"cue": "reid-ema"})
        p.add_argument("--data", type=Path, default=data_root())
        p.add_argument("--halves-dir", type=Path, default=Path("/tmp/halves"))
        p.add_argument("--cache-dir", type=Path, default=None)
    args = parser.parse_args()
    if args.command == "fit":
        what = args.provenance or f"fit on {args.pairs.name}"
        scorer = fit_on(load_pairs(args.pairs), set(args.leave_out), what)
        scorer.save(args.out)
        print(describe(scorer))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    split = args.split if args.command == "collect" else "full"
    folders = halves(args.data, args.halves_dir, split)
    scorer = PointScorer([], None, args.cache_dir, args.halves_dir / "camera_motion" / split)
    scorer.sequences = [(f, load_sequence(f, with_gt=False, score_rule=None)) for f in folders]
    pairs = collect(folders, args.point, scorer)
    save_pairs(args.out / f"pairs_{split}.npz", pairs)
    if args.command == "collect":
        return
    run_loso(args, folders, scorer, pairs)


def run_loso(args, folders, scorer: PointScorer, pairs: dict) -> None:
    """Each main sequence left out: fit on the rest, score it, defaults beside."""
    rows = []
    for name in MAIN_SEQUENCES:
        fitted = fit_on(pairs, {name}, f"loso without {name}, point {json.dumps(args.point)}")
        if args.rounds == 2:
            path = args.out / f"scorer_without_{name}_round1.json"
            fitted.save(path)
            others = [(f, s) for f, s in scorer.sequences if s.info.name != name]
            more = collect([f for f, _ in others], learned_point(args.point, path), scorer)
            merged = {
                k: (
                    *(np.concatenate(ab) for ab in zip(pairs[k][:3], more[k][:3], strict=True)),
                    more[k][3],
                )
                for k in more
            }
            fitted = fit_on(merged, set(), f"loso without {name}, two rounds")
        path = args.out / f"scorer_without_{name}.json"
        fitted.save(path)
        only = [(f, s) for f, s in scorer.sequences if s.info.name == name]
        left = PointScorer(only, None, scorer.cache_dir, scorer.motion_store)
        left.precomputed = {}
        learned = left(learned_point(args.point, path))
        base = left(args.point)
        rows.append((name, learned["per_sequence"][name], base["per_sequence"][name]))
        print(f"{name}: learned {rows[-1][1]}  defaults {rows[-1][2]}", flush=True)
    (args.out / "loso.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
