"""Constant-velocity Kalman filter in image space, vectorised over tracks.

The model is DeepSORT's / ByteTrack's: the state is ``x, y, a, h, vx, vy, va, vh`` (box centre,
aspect ratio w/h, height and their velocities), the measurement is ``x, y, a, h``, and the
noise standard deviations scale with the box height (``std_weight_*``), except for the aspect
ratio, which gets fixed small values. All functions take and return whole batches:
``mean (k, 8)``, ``cov (k, 8, 8)``, ``measurements (k, 4)``.
"""

from __future__ import annotations

import numpy as np

STATE_DIM = 8
MEASUREMENT_DIM = 4

# Fixed noise of the aspect ratio (and its velocity), as DeepSORT: it is unitless and nearly
# constant for a given object, so it must not scale with the height.
_ASPECT_STD_INIT = 1e-2
_ASPECT_VELOCITY_STD_INIT = 1e-5
_ASPECT_STD_PROCESS = 1e-2
_ASPECT_VELOCITY_STD_PROCESS = 1e-5
_ASPECT_STD_MEASUREMENT = 1e-1
# A new track knows its position from one detection but nothing of its velocity: DeepSORT
# widens the initial position std by 2x and the velocity std by 10x.
_INIT_POSITION_SCALE = 2.0
_INIT_VELOCITY_SCALE = 10.0

_DIAG = np.arange(STATE_DIM)
_MEAS_DIAG = np.arange(MEASUREMENT_DIM)


def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """boxes: (k, 4) x1, y1, x2, y2 -> (k, 4) centre x, centre y, aspect w/h, height."""
    boxes = np.asarray(boxes, dtype=np.float64)
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    return np.stack([boxes[:, 0] + w / 2, boxes[:, 1] + h / 2, w / h, h], axis=1)


def xyah_to_xyxy(xyah: np.ndarray) -> np.ndarray:
    """xyah: (k, >=4) centre x, centre y, aspect, height (a state works too) -> (k, 4) x1y1x2y2."""
    half = np.empty((len(xyah), 2))
    half[:, 1] = xyah[:, 3] / 2
    half[:, 0] = xyah[:, 2] * half[:, 1]
    centre = xyah[:, :2]
    return np.concatenate([centre - half, centre + half], axis=1)


class KalmanFilter:
    """Batched constant-velocity Kalman filter (one time step = one frame).

    Args:
        std_weight_position: position noise std relative to the box height (1/20 in ByteTrack).
        std_weight_velocity: velocity noise std relative to the box height (1/160 in ByteTrack).
        dt: time step of the motion model, in frames.
    """

    def __init__(
        self,
        std_weight_position: float = 1.0 / 20,
        std_weight_velocity: float = 1.0 / 160,
        dt: float = 1.0,
    ):
        self.std_weight_position = std_weight_position
        self.std_weight_velocity = std_weight_velocity
        self.motion_mat = np.eye(STATE_DIM)
        self.motion_mat[:MEASUREMENT_DIM, MEASUREMENT_DIM:] = dt * np.eye(MEASUREMENT_DIM)
        # H = [I 0]: the measurement is the first half of the state. update() and project()
        # use that by slicing instead of multiplying by H.
        self.update_mat = np.eye(MEASUREMENT_DIM, STATE_DIM)
        # Noise stds are h * scale + offset per state (or measurement) entry: positions and
        # velocities scale with the box height, the aspect ratio gets a fixed std.
        pos, vel = std_weight_position, std_weight_velocity
        ip, iv = _INIT_POSITION_SCALE * pos, _INIT_VELOCITY_SCALE * vel
        self._init_scale = np.array([ip, ip, 0, ip, iv, iv, 0, iv])
        self._init_offset = np.array(
            [0, 0, _ASPECT_STD_INIT, 0, 0, 0, _ASPECT_VELOCITY_STD_INIT, 0]
        )
        self._process_scale = np.array([pos, pos, 0, pos, vel, vel, 0, vel])
        self._process_offset = np.array(
            [0, 0, _ASPECT_STD_PROCESS, 0, 0, 0, _ASPECT_VELOCITY_STD_PROCESS, 0]
        )
        self._measurement_scale = np.array([pos, pos, 0, pos])
        self._measurement_offset = np.array([0, 0, _ASPECT_STD_MEASUREMENT, 0])

    def _noise_std(self, h: np.ndarray, scale: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """(k,) heights -> (k, len(scale)) stds ``h * scale + offset``."""
        return h[:, None] * scale + offset

    def initiate(self, measurements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """measurements: (k, 4) xyah -> mean (k, 8) with zero velocity, cov (k, 8, 8) diagonal."""
        measurements = np.asarray(measurements, dtype=np.float64).reshape(-1, MEASUREMENT_DIM)
        k = len(measurements)
        mean = np.concatenate([measurements, np.zeros((k, MEASUREMENT_DIM))], axis=1)
        std = self._noise_std(measurements[:, 3], self._init_scale, self._init_offset)
        cov = np.zeros((k, STATE_DIM, STATE_DIM))
        cov[:, _DIAG, _DIAG] = std**2
        return mean, cov

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step ahead: mean (k, 8), cov (k, 8, 8) -> predicted mean, cov (new arrays)."""
        std = self._noise_std(mean[:, 3], self._process_scale, self._process_offset)
        new_mean = mean @ self.motion_mat.T
        new_cov = self.motion_mat @ cov @ self.motion_mat.T
        new_cov[:, _DIAG, _DIAG] += std**2
        return new_mean, new_cov

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State -> measurement space: mean (k, 4) = H x, cov (k, 4, 4) = H P H^T + R."""
        std = self._noise_std(mean[:, 3], self._measurement_scale, self._measurement_offset)
        projected_cov = cov[:, :MEASUREMENT_DIM, :MEASUREMENT_DIM].copy()
        projected_cov[:, _MEAS_DIAG, _MEAS_DIAG] += std**2
        return mean[:, :MEASUREMENT_DIM].copy(), projected_cov

    def update(
        self, mean: np.ndarray, cov: np.ndarray, measurements: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct mean (k, 8), cov (k, 8, 8) with measurements (k, 4) xyah (row i with row i)."""
        projected_mean, projected_cov = self.project(mean, cov)
        # K = P H^T S^-1, solved as S K^T = H P^T (S is symmetric positive definite).
        cov_ht = cov[:, :, :MEASUREMENT_DIM]  # (k, 8, 4) = P H^T
        gain = np.linalg.solve(projected_cov, cov_ht.transpose(0, 2, 1)).transpose(0, 2, 1)
        innovation = np.asarray(measurements, dtype=np.float64) - projected_mean
        new_mean = mean + np.einsum("kij,kj->ki", gain, innovation)
        new_cov = cov - gain @ projected_cov @ gain.transpose(0, 2, 1)
        return new_mean, new_cov
