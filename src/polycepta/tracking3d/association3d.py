"""Association helpers of the 3D tracker's cascade options (issue #17, 2026-12-18), vectorised
over tracks: per-track distance gates, the order of the first stage by frames since the last
match, and a velocity prior for new tracks from the previous frame's leftover detections.

Every helper is the identity of the old behaviour at its option's default (no gate factor, one
level holding every track, no prior).
"""

from __future__ import annotations

import numpy as np

from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.cost3d import centre_distance

# State columns of the velocity (kalman3d's layout x y z yaw l w h vx vy vz).
VELOCITY = slice(7, 10)


def gate_reach(config: Tracker3DConfig, mean: np.ndarray, missed: np.ndarray) -> np.ndarray | None:
    """(m,) each track's distance gate as a multiple of ``dist_gate`` (>= 1); None when
    every gate is ``dist_gate`` (the options off, or not the "dist" cost).

    The gate grows by ``dist_gate_per_miss`` metres per frame the track went unmatched
    (``missed``, (m,)) and by ``dist_gate_per_speed`` times its speed (metres per frame):
    a coasting or fast track's prediction is further off than a fresh, slow one's, so a
    single gate is either too tight for those or too loose for the rest. Capped at
    ``dist_gate_max``. Only the "dist" cost has metres to grow.
    """
    c = config
    if c.cost != "dist" or (c.dist_gate_per_miss == 0 and c.dist_gate_per_speed == 0):
        return None
    speed = np.linalg.norm(mean[:, VELOCITY], axis=1)
    gate = c.dist_gate + c.dist_gate_per_miss * missed + c.dist_gate_per_speed * speed
    return np.minimum(gate, max(c.dist_gate_max, c.dist_gate)) / c.dist_gate


def age_levels(missed: np.ndarray, by_age: bool) -> list[np.ndarray]:
    """Track rows grouped for the first stage: one group of every track, or (``by_age``,
    DeepSORT's matching cascade) one group per number of missed frames, fewest first, so a
    track seen last frame takes its detection before a coasting one can."""
    rows = np.arange(len(missed))
    if not by_age:
        return [rows]
    return [rows[missed == k] for k in np.unique(missed)]


def birth_velocity(
    new_boxes: np.ndarray, leftover: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity prior of new tracks: (k, 7) boxes of this frame's births, (p, 7) boxes of
    the previous frame's detections that neither matched a track nor started one ->
    (k, 3) velocities (metres per frame), (k,) bool has a prior.

    Births and leftovers are paired one-to-one by centre distance below ``gate`` (metres):
    a car often shows first as a low-scoring box that no track takes, so one frame of its
    motion is known when its first high box starts the track (zero velocity otherwise).
    """
    velocity = np.zeros((len(new_boxes), 3))
    has = np.zeros(len(new_boxes), bool)
    if gate <= 0 or len(new_boxes) == 0 or len(leftover) == 0:
        return velocity, has
    distance = centre_distance(new_boxes, leftover)
    matches, _, _ = linear_assignment(np.where(distance < gate, distance, np.inf), gate)
    velocity[matches[:, 0]] = new_boxes[matches[:, 0], :3] - leftover[matches[:, 1], :3]
    has[matches[:, 0]] = True
    return velocity, has
