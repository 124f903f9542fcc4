"""Constant-velocity Kalman filter over 3D boxes (AB3DMOT's model), vectorised over tracks.

State (10): ``x, y, z, yaw, l, w, h, vx, vy, vz``; measurement (7): ``x, y, z, yaw, l, w, h``
(note: the state orders yaw before the sizes, the box rows of :mod:`.boxes` after them; the
functions here take and return boxes in the box layout). One step is one frame.

Yaw is an angle: AB3DMOT (Weng et al., IROS 2020) turns a measured heading that differs from
the prediction by more than 90 degrees by 180 degrees before the update (detectors often
confuse front and back, and a box turned by pi is the same box), then wraps the result.
Batches: ``mean (k, 10)``, ``cov (k, 10, 10)``, ``boxes (k, 7)``.
"""

from __future__ import annotations

import numpy as np

from polycepta.io.kitti3d import wrap_angle

STATE_DIM = 10
MEASUREMENT_DIM = 7
STATE_YAW = 3
# box layout x y z l w h yaw <-> state layout x y z yaw l w h
_BOX_TO_STATE = np.array([0, 1, 2, 6, 3, 4, 5])
_STATE_TO_BOX = np.array([0, 1, 2, 4, 5, 6, 3])


def boxes_to_measurements(boxes: np.ndarray) -> np.ndarray:
    """(k, 7) boxes ``x y z l w h yaw`` -> (k, 7) measurements ``x y z yaw l w h``."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, MEASUREMENT_DIM)[:, _BOX_TO_STATE]


def states_to_boxes(mean: np.ndarray) -> np.ndarray:
    """(k, >=7) states -> (k, 7) boxes ``x y z l w h yaw``."""
    return mean[:, _STATE_TO_BOX]


def aligned_yaw(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Measured yaws (k,) turned by pi where they are more than pi/2 off the prediction (k,),
    expressed next to the prediction (``predicted + d`` with ``|d| <= pi/2``)."""
    diff = wrap_angle(measured - predicted)
    diff = np.where(np.abs(diff) > np.pi / 2, wrap_angle(diff + np.pi), diff)
    return predicted + diff


class KalmanFilter3D:
    """Batched constant-velocity filter with diagonal, constant noise.

    Args (standard deviations):
        init_std: (7,) of a new track's measured part ``x y z yaw l w h``.
        init_velocity_std: of a new track's velocity (unknown from one detection).
        process_std: (7,) per frame of ``x y z yaw l w h``.
        process_velocity_std: per frame of the velocity.
        measurement_std: (7,) of a detection's ``x y z yaw l w h``.
    """

    def __init__(
        self,
        init_std: np.ndarray,
        init_velocity_std: float,
        process_std: np.ndarray,
        process_velocity_std: float,
        measurement_std: np.ndarray,
    ):
        self.motion_mat = np.eye(STATE_DIM)
        self.motion_mat[:3, 7:] = np.eye(3)  # x += vx etc. (dt = 1 frame)
        self._init_var = np.concatenate([np.asarray(init_std), [init_velocity_std] * 3]) ** 2
        self._process_var = (
            np.concatenate([np.asarray(process_std), [process_velocity_std] * 3]) ** 2
        )
        self._measurement_var = np.asarray(measurement_std, dtype=np.float64) ** 2

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 7) boxes -> mean (k, 10) with zero velocity, cov (k, 10, 10) diagonal."""
        z = boxes_to_measurements(boxes)
        mean = np.concatenate([z, np.zeros((len(z), 3))], axis=1)
        cov = np.zeros((len(z), STATE_DIM, STATE_DIM))
        cov[:, np.arange(STATE_DIM), np.arange(STATE_DIM)] = self._init_var
        return mean, cov

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One frame ahead: mean (k, 10), cov (k, 10, 10) -> new arrays."""
        f = self.motion_mat
        new_mean = mean @ f.T
        new_mean[:, STATE_YAW] = wrap_angle(new_mean[:, STATE_YAW])
        new_cov = f @ cov @ f.T
        new_cov[:, np.arange(STATE_DIM), np.arange(STATE_DIM)] += self._process_var
        return new_mean, new_cov

    def update(
        self,
        mean: np.ndarray,
        cov: np.ndarray,
        boxes: np.ndarray,
        std_scale: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct mean (k, 10), cov (k, 10, 10) with detections (k, 7) (row i with row i);
        ``std_scale`` (k,) multiplies each detection's measurement standard deviations."""
        z = boxes_to_measurements(boxes)
        z[:, STATE_YAW] = aligned_yaw(z[:, STATE_YAW], mean[:, STATE_YAW])
        d = MEASUREMENT_DIM
        variance = np.broadcast_to(self._measurement_var, (len(z), d))
        if std_scale is not None:
            variance = variance * np.square(std_scale)[:, None]
        # H = [I 0]: H P H^T + R and P H^T are slices of P.
        s = cov[:, :d, :d].copy()
        s[:, np.arange(d), np.arange(d)] += variance
        gain = np.linalg.solve(s, cov[:, :d, :]).transpose(0, 2, 1)  # (k, 10, 7)
        innovation = z - mean[:, :d]
        new_mean = mean + np.einsum("kij,kj->ki", gain, innovation)
        new_mean[:, STATE_YAW] = wrap_angle(new_mean[:, STATE_YAW])
        new_cov = cov - gain @ cov[:, :d, :]
        return new_mean, new_cov
