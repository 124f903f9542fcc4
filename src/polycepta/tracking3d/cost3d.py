"""3D association costs: centre distance, rotated BEV / 3D IoU and GIoU, vectorised over pairs.

Orientation as in :mod:`polycepta.tracking.cost`: every matrix is ``(m, n)``, tracks by
detections. Boxes are ``(k, 7)`` rows ``x, y, z, l, w, h, yaw`` (:mod:`.boxes`).

The rotated-rectangle intersection is computed without a geometry library: for a pair of
convex quadrilaterals the intersection polygon's vertices are the corners of each inside the
other plus the crossings of their edges (at most 4 + 4 + 16 candidates); sorted by angle about
their mean they form the convex intersection polygon, whose shoelace area is the overlap.
All candidate pairs are handled at once with fixed-size arrays and a validity mask.

GIoU (Rezatofighi et al. 2019, in 3D as AB3DMOT's) is ``IoU - (C - U) / C`` with ``U`` the
union and ``C`` the smallest convex region enclosing both boxes: the convex hull of the eight
footprint corners in BEV, times the height span of the two boxes in 3D. It lies in (-1, 1] and,
unlike the IoU, still ranks pairs that do not overlap. The hull area is found without a loop:
an ordered corner pair (i, j) is a hull edge when no corner lies to its right and every
corner on its line lies on the segment (so collinear corners give one edge, not three);
repeated corners count once. The shoelace sum over those edges is the hull area.
"""

from __future__ import annotations

import numpy as np

from polycepta.tracking3d.boxes import BOX_DIM, H, L, W, Y, bev_corners

COST_NAMES = ("dist", "iou_bev", "iou_3d", "giou_bev", "giou_3d")
GIOU_COSTS = ("giou_bev", "giou_3d")
# Tolerance of the inside and edge-crossing tests, in metres (and metres squared).
_EPS = 1e-9


def centre_distance(track_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
    """(m, 7), (n, 7) -> (m, n) Euclidean distance of the bottom centres, in metres."""
    a = np.asarray(track_boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    b = np.asarray(det_boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    diff = a[:, None, :3] - b[None, :, :3]
    return np.sqrt(np.einsum("mnk,mnk->mn", diff, diff))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z of the 2D cross product over the last axis."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _inside(points: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """points (p, k, 2) inside convex quads (p, 4, 2) (either orientation) -> (p, k) bool."""
    edge = np.roll(quad, -1, axis=1) - quad  # (p, 4, 2)
    rel = points[:, :, None, :] - quad[:, None, :, :]  # (p, k, 4, 2)
    side = _cross(edge[:, None], rel)  # (p, k, 4)
    return (side >= -_EPS).all(axis=2) | (side <= _EPS).all(axis=2)


def _edge_crossings(qa: np.ndarray, qb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crossings of the 4 edges of qa with the 4 of qb: (p, 16, 2) points, (p, 16) valid."""
    a0, b0 = qa[:, :, None, :], qb[:, None, :, :]  # (p, 4, 1, 2), (p, 1, 4, 2)
    r = np.roll(qa, -1, axis=1)[:, :, None, :] - a0
    s = np.roll(qb, -1, axis=1)[:, None, :, :] - b0
    denom = _cross(r, s)  # (p, 4, 4); parallel edges have none
    offset = b0 - a0
    ok = np.abs(denom) > _EPS
    safe = np.where(ok, denom, 1.0)
    t = _cross(offset, s) / safe
    u = _cross(offset, r) / safe
    ok &= (t >= -_EPS) & (t <= 1 + _EPS) & (u >= -_EPS) & (u <= 1 + _EPS)
    points = a0 + t[..., None] * r
    p = len(qa)
    return points.reshape(p, 16, 2), ok.reshape(p, 16)


def quad_intersection_area(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Overlap area of convex quadrilateral pairs: qa, qb (p, 4, 2) -> (p,)."""
    if len(qa) == 0:
        return np.zeros(0)
    cross_pts, cross_ok = _edge_crossings(qa, qb)
    points = np.concatenate([qa, qb, cross_pts], axis=1)  # (p, 24, 2)
    valid = np.concatenate([_inside(qa, qb), _inside(qb, qa), cross_ok], axis=1)
    count = valid.sum(axis=1)
    centre = (points * valid[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    rel = points - centre[:, None, :]
    angle = np.where(valid, np.arctan2(rel[..., 1], rel[..., 0]), np.inf)
    order = np.argsort(angle, axis=1)
    rel = np.take_along_axis(rel, order[..., None], axis=1)
    ok = np.take_along_axis(valid, order, axis=1)
    # Invalid slots (sorted last) repeat the first vertex: their shoelace terms vanish, and
    # the term from the last valid vertex to the first closes the polygon.
    rel = np.where(ok[..., None], rel, rel[:, :1, :])
    area = 0.5 * np.abs(_cross(rel, np.roll(rel, -1, axis=1)).sum(axis=1))
    return np.where(count >= 3, area, 0.0)


def convex_hull_area(points: np.ndarray) -> np.ndarray:
    """Area of the convex hull of each point set: points (p, k, 2) -> (p,)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0)
    pts = points - points.mean(axis=1, keepdims=True)
    x, z = pts[..., 0], pts[..., 1]  # (p, k)
    k = pts.shape[1]
    dx = x[:, None, :] - x[:, :, None]  # (p, i, j): p_j - p_i (also p_q - p_i with q for j)
    dz = z[:, None, :] - z[:, :, None]
    # A point equal to an earlier one of its set is ignored (identical boxes, shared corners).
    same = (np.abs(dx) <= _EPS) & (np.abs(dz) <= _EPS)
    unique = ~(same & np.tril(np.ones((k, k), bool), -1)).any(axis=2)  # (p, k)
    ex, ez = dx[:, :, :, None], dz[:, :, :, None]  # edge i -> j
    rx, rz = dx[:, :, None, :], dz[:, :, None, :]  # i -> q
    side = ex * rz - ez * rx  # (p, i, j, q)
    along = ex * rx + ez * rz
    length2 = dx * dx + dz * dz  # (p, i, j)
    on_segment = (np.abs(side) <= _EPS) & (along >= -_EPS) & (along <= length2[..., None] + _EPS)
    ok = (side > _EPS) | on_segment | ~unique[:, None, None, :]
    is_edge = ok.all(axis=3) & (length2 > _EPS) & unique[:, :, None] & unique[:, None, :]
    terms = x[:, :, None] * z[:, None, :] - z[:, :, None] * x[:, None, :]  # cross(p_i, p_j)
    return 0.5 * np.abs(np.where(is_edge, terms, 0.0).sum(axis=(1, 2)))


def _reachable_pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs whose footprints can overlap (centres closer than the half diagonals)."""
    reach = 0.5 * np.hypot(a[:, L], a[:, W])[:, None] + 0.5 * np.hypot(b[:, L], b[:, W])[None]
    dx = a[:, None, 0] - b[None, :, 0]
    dz = a[:, None, 2] - b[None, :, 2]
    return np.nonzero(dx * dx + dz * dz < reach * reach)


def _pair_overlap(a, b, ca, cb, i, j, in_3d: bool):
    """Intersection and union areas (volumes in 3D) of the pairs (a[i], b[j]); ca, cb: the
    boxes' BEV corners."""
    inter = quad_intersection_area(ca[i], cb[j])
    size_a, size_b = a[i, L] * a[i, W], b[j, L] * b[j, W]
    if in_3d:
        # y points down and y is the bottom: a box spans [y - h, y].
        top = np.maximum(a[i, Y] - a[i, H], b[j, Y] - b[j, H])
        inter = inter * np.maximum(np.minimum(a[i, Y], b[j, Y]) - top, 0.0)
        size_a, size_b = size_a * a[i, H], size_b * b[j, H]
    return inter, size_a + size_b - inter


def _iou(track_boxes: np.ndarray, det_boxes: np.ndarray, in_3d: bool) -> np.ndarray:
    a = np.asarray(track_boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    b = np.asarray(det_boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    out = np.zeros((len(a), len(b)))
    if len(a) == 0 or len(b) == 0:
        return out
    i, j = _reachable_pairs(a, b)
    if len(i) == 0:
        return out
    inter, union = _pair_overlap(a, b, bev_corners(a), bev_corners(b), i, j, in_3d)
    out[i, j] = np.where(union > 0, inter / np.maximum(union, _EPS), 0.0)
    return out


def _giou(a: np.ndarray, b: np.ndarray, in_3d: bool, reach: float, floor: float):
    a = np.asarray(a, dtype=np.float64).reshape(-1, BOX_DIM)
    b = np.asarray(b, dtype=np.float64).reshape(-1, BOX_DIM)
    out = np.full((len(a), len(b)), -1.0)
    if len(a) == 0 or len(b) == 0:
        return out
    i, j = np.nonzero(centre_distance(a, b) < reach)
    ca, cb = bev_corners(a), bev_corners(b)
    inter, union = _pair_overlap(a, b, ca, cb, i, j, in_3d)
    iou = inter / np.maximum(union, _EPS)
    keep = iou > floor  # GIoU <= IoU: the others cannot pass a gate at ``floor``
    i, j, iou, union = i[keep], j[keep], iou[keep], np.maximum(union[keep], _EPS)
    hull = convex_hull_area(np.concatenate([ca[i], cb[j]], axis=1))
    if in_3d:
        span = np.maximum(a[i, Y], b[j, Y]) - np.minimum(a[i, Y] - a[i, H], b[j, Y] - b[j, H])
        hull = hull * span
    enclosing = np.maximum(hull, union)
    out[i, j] = iou - (enclosing - union) / enclosing
    return out


def giou_bev(
    track_boxes: np.ndarray, det_boxes: np.ndarray, reach: float = np.inf, floor: float = -1.0
) -> np.ndarray:
    """(m, 7), (n, 7) -> (m, n) GIoU of the rotated ground-plane footprints, in (-1, 1].

    Pairs whose bottom centres are ``reach`` metres or more apart, and pairs whose IoU is at
    or below ``floor`` (their GIoU is too: GIoU <= IoU), are not computed: -1."""
    return _giou(track_boxes, det_boxes, False, reach, floor)


def giou_3d(
    track_boxes: np.ndarray, det_boxes: np.ndarray, reach: float = np.inf, floor: float = -1.0
) -> np.ndarray:
    """(m, 7), (n, 7) -> (m, n) GIoU of the upright 3D boxes (BEV hull x height span); the
    pairs :func:`giou_bev` skips are -1 here too."""
    return _giou(track_boxes, det_boxes, True, reach, floor)


def iou_bev(track_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
    """(m, 7), (n, 7) -> (m, n) IoU of the rotated ground-plane footprints."""
    return _iou(track_boxes, det_boxes, in_3d=False)


def iou_3d(track_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
    """(m, 7), (n, 7) -> (m, n) IoU of the upright 3D boxes (footprint x height overlap)."""
    return _iou(track_boxes, det_boxes, in_3d=True)


def trajectory_cost(
    name: str,
    track_boxes: np.ndarray,
    det_boxes: np.ndarray,
    reach: float = np.inf,
    floor: float = -1.0,
) -> np.ndarray:
    """The paper's trajectory cost C_k (lower is better), (m, n): metres for ``dist``,
    ``1 - IoU`` for ``iou_bev`` and ``iou_3d`` (in [0, 1]), ``1 - GIoU`` for ``giou_bev`` and
    ``giou_3d`` (in [0, 2); the pairs :func:`giou_bev` skips by ``reach`` and ``floor`` cost
    2)."""
    if name == "dist":
        return centre_distance(track_boxes, det_boxes)
    if name == "iou_bev":
        return 1.0 - iou_bev(track_boxes, det_boxes)
    if name == "iou_3d":
        return 1.0 - iou_3d(track_boxes, det_boxes)
    if name == "giou_bev":
        return 1.0 - giou_bev(track_boxes, det_boxes, reach, floor)
    if name == "giou_3d":
        return 1.0 - giou_3d(track_boxes, det_boxes, reach, floor)
    raise ValueError(f"unknown 3D cost {name!r}: one of {', '.join(COST_NAMES)}")
