"""Homogeneous-coordinate transforms between two vehicles' BEV frames (Eq. (10)).

A vehicle's BEV frame has its origin at the vehicle, x forward, y to the left,
in metres. Eq. (10) builds the translation matrix T and the counter-clockwise
rotation matrix Θ from the pose difference and composes T̂ = T × Θ.

Reading of Eq. (10). For a receiver (the ego, index 0 in the paper) and a sender
(index 1) with Δθ = θ_0 - θ_1, the map x ↦ T(Δ) Θ(Δθ) x takes a point in the
*receiver's* frame to the same point in the *sender's* frame when the
translation is Δ = R(-θ_1)(t_0 - t_1), the displacement (x_0 - x_1, y_0 - y_1)
expressed in the sender's axes; for a sender whose axes are the world's
(θ_1 = 0) this is the paper's Δx = x_0 - x_1, Δy = y_0 - y_1 literally. A map
from receiver to sender coordinates is exactly what resampling needs: the
receiver's pixel p takes its value from the sender's pixel T̂ p, which is how
:func:`warp_to_receiver` calls OpenCV's ``warpAffine`` (``WARP_INVERSE_MAP``).
"""

from __future__ import annotations

import cv2
import numpy as np


def translation_matrix(dx: float, dy: float) -> np.ndarray:
    """T of Eq. (10)."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def rotation_matrix(dtheta: float) -> np.ndarray:
    """Θ of Eq. (10): counter-clockwise rotation by ``dtheta`` rad."""
    c, s = np.cos(dtheta), np.sin(dtheta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def receiver_to_sender(pose_rx: tuple[float, float, float], pose_tx: tuple[float, float, float]) -> np.ndarray:
    """T̂ = T × Θ (Eq. (10)): receiver-frame metres -> sender-frame metres, as a 3×3 matrix.

    Poses are (x, y, θ) in the world frame (m, m, rad).
    """
    x0, y0, th0 = pose_rx
    x1, y1, th1 = pose_tx
    c, s = np.cos(th1), np.sin(th1)
    dx, dy = x0 - x1, y0 - y1
    return translation_matrix(c * dx + s * dy, -s * dx + c * dy) @ rotation_matrix(th0 - th1)


def world_to_frame(pose: tuple[float, float, float], xy: np.ndarray) -> np.ndarray:
    """World points (…, 2) into the BEV frame of a vehicle at ``pose``."""
    x0, y0, th = pose
    c, s = np.cos(th), np.sin(th)
    d = np.asarray(xy, dtype=float) - np.array([x0, y0])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def pixel_matrix(size_px: int, resolution_m: float) -> np.ndarray:
    """Metres (x forward, y left) -> pixels (column right, row down) of a square BEV centred on the vehicle."""
    c = (size_px - 1) / 2.0
    return np.array([[1.0 / resolution_m, 0.0, c], [0.0, -1.0 / resolution_m, c], [0.0, 0.0, 1.0]])


def pixel_matrix_inverse(size_px: int, resolution_m: float) -> np.ndarray:
    """Pixels -> metres, the inverse of :func:`pixel_matrix`."""
    c = (size_px - 1) / 2.0
    return np.array([[resolution_m, 0.0, -c * resolution_m], [0.0, -resolution_m, c * resolution_m], [0.0, 0.0, 1.0]])


def warp_to_receiver(
    bev_tx: np.ndarray,
    pose_rx: tuple[float, float, float],
    pose_tx: tuple[float, float, float],
    resolution_m: float,
    roi: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """The sender's BEV resampled on the receiver's pixel grid (BEV' = T̂ × BEV of Eq. (11)).

    ``roi`` = (col0, row0, width, height) restricts the output to that window of
    the receiver's grid; the default is the whole grid.
    """
    size = bev_tx.shape[0]
    m = pixel_matrix(size, resolution_m) @ receiver_to_sender(pose_rx, pose_tx) @ pixel_matrix_inverse(size, resolution_m)
    c0, r0, w, h = roi if roi is not None else (0, 0, size, size)
    m = m @ translation_matrix(c0, r0)
    return cv2.warpAffine(
        bev_tx, m[:2], (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
