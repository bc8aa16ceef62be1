"""Priority weights by BEV match (Sec. IV-B, Eq. (11)), with the degradation of what the receiver gets.

For a link i → j (sender i, ego j):

1. BEV_i, what i perceives, reaches j degraded by the codec and the link:
   blurred with a Gaussian of std ``blur_m·(r_max/r_ij - 1)`` metres, r relative
   to the top ratio r_max of the scenario's reading, so that ``blur_m`` means the
   same in both (no blur at r_max, ``blur_m`` at r_max/2; in the paper's reading
   r = 0.3 smears the boxes by 1.08 m with the default 0.5 m), and scaled by the link quality q_ij ∈ [0, 1], the fraction of
   the frame that arrives (frame success at the link's SNR times d_ij/A_i, see
   :meth:`pacp_optimizer.problem.Problem.priorities`);
2. it is mapped into j's frame with T̂ = T × Θ of Eq. (10) (OpenCV ``warpAffine``,
   :mod:`pacp_optimizer.transforms`);
3. [·]_π keeps only the pixels of the objects both vehicles perceive (j's boxes
   of them);
4. P_ij = ‖[BEV_j ∩ BEV_i']_π‖₂ / ‖[BEV_j]_π‖₂, with ∩ the pixel-wise minimum.

The paper prints the denominator as the pixel sum |[BEV_j]_π|. An L2 norm over
an L1 sum is not scale-free (for binary boxes it is 1/sqrt(box area in pixels),
so P would depend on the raster resolution and on object size, and identical
views would not score 1); with the same norm above and below, P ∈ [0, 1], and
P = 1 for identical undegraded views, which is the behaviour the paper's text
describes ("if two views are very close ... P will be very high"). A link whose
vehicles perceive no common object gets P = 0 and is dropped by the gate.
"""

from __future__ import annotations

import cv2
import numpy as np

from .perception import Perception
from .transforms import warp_to_receiver
from .world import World


def blur_std_m(r: np.ndarray | float, blur_m: float, r_max: float) -> np.ndarray:
    """BEV blur (m) after compression at ratio r: blur_m·(r_max/r - 1), none at the top ratio r_max."""
    return blur_m * np.maximum(r_max / np.asarray(r, dtype=float) - 1.0, 0.0)


class BevMatch:
    """Eq. (11) for a fixed set of candidate links.

    Per link, the sender's BEV is warped once onto a window around the common
    objects (with a margin for the widest blur); the blurred pixels under
    [·]_π are cached per (link, ratio), so a priority update costs a minimum
    and a norm per link.
    """

    def __init__(self, world: World, perception: Perception, tx: np.ndarray, rx: np.ndarray, blur_m: float, r_min: float,
                 r_max: float):
        self._world, self._per = world, perception
        self._tx, self._rx = tx, rx
        self._blur_m, self._r_max = blur_m, r_max
        self._margin = int(np.ceil(3 * float(blur_std_m(r_min, blur_m, r_max)) / perception.resolution_m)) + 1
        self._warped: dict[int, np.ndarray] = {}
        self._cache: dict[tuple[int, float], np.ndarray] = {}
        self._roi: list = []
        for i, j in zip(tx, rx):
            common = np.intersect1d(perception.seen[i], perception.seen[j], assume_unique=True)
            if common.size == 0:
                self._roi.append(None)
                continue
            b = perception.bbox[j][np.searchsorted(perception.seen[j], common)]
            c0, r0 = b[:, 0].min(), b[:, 1].min()
            c1, r1 = b[:, 2].max(), b[:, 3].max()
            pi = np.isin(perception.labels[j, r0:r1, c0:c1], common)
            ref = perception.bev[j, r0:r1, c0:c1][pi]
            den = float(np.sqrt(np.dot(ref, ref)))
            self._roi.append(((int(c0), int(r0), int(c1 - c0), int(r1 - r0)), pi, ref, den) if den > 0 else None)

    def _received(self, link: int, r: float) -> np.ndarray:
        """Sender's BEV after the codec, in the receiver's frame, at the [·]_π pixels (quality q = 1)."""
        key = (link, round(float(r), 9))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        (c0, r0, w, h), pi, _, _ = self._roi[link]
        m = self._margin
        warped = self._warped.get(link)
        if warped is None:
            i, j = int(self._tx[link]), int(self._rx[link])
            wd = self._world
            warped = self._warped[link] = warp_to_receiver(
                self._per.bev[i],
                (wd.x[j], wd.y[j], wd.theta[j]),
                (wd.x[i], wd.y[i], wd.theta[i]),
                self._per.resolution_m,
                roi=(c0 - m, r0 - m, w + 2 * m, h + 2 * m),
            )
        sigma_px = float(blur_std_m(r, self._blur_m, self._r_max)) / self._per.resolution_m
        blurred = cv2.GaussianBlur(warped, (0, 0), sigmaX=sigma_px, borderType=cv2.BORDER_CONSTANT) if sigma_px > 0.05 else warped
        out = self._cache[key] = blurred[m : m + h, m : m + w][pi]
        return out

    def __call__(self, r: np.ndarray, q: np.ndarray, links: np.ndarray | None = None) -> np.ndarray:
        """P_ij for ``links`` (default: all) at ratios ``r`` and link qualities ``q`` (arrays over those links)."""
        links = np.arange(len(self._roi)) if links is None else np.asarray(links)
        out = np.zeros(links.size)
        active, got, refs, dens = [], [], [], []
        for k, (link, rk, qk) in enumerate(zip(links.tolist(), np.asarray(r, float).tolist(), np.asarray(q, float).tolist())):
            roi = self._roi[link]
            if roi is None or qk <= 0:
                continue
            active.append(k)
            got.append(qk * self._received(link, rk))
            refs.append(roi[2])
            dens.append(roi[3])
        if active:
            sizes = [g.size for g in got]
            m = np.minimum(np.concatenate(refs), np.concatenate(got))
            sq = np.add.reduceat(m * m, np.r_[0, np.cumsum(sizes)[:-1]])
            out[active] = np.sqrt(sq) / np.array(dens)
        return out
