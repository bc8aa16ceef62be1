"""The coverage term I(S_i) of Eq. (12): area of the union of the linked senders' perception regions.

Regions are boolean rasters on a world grid over the road (see
:mod:`pacp_optimizer.perception`); a receiver's union lives in a window that
spans the regions of all its candidate senders, so adding a sender is an OR
and its marginal gain a count of newly covered pixels. The union is of the
*senders'* regions only, J_i = {j | s_ji = 1}, as in the paper, so
I(∅) = 0 and the set function is normalised, monotone and submodular
(Definition 3).
"""

from __future__ import annotations

import numpy as np

from .perception import Perception


class Coverage:
    """Union areas (m²) of perception regions, per receiver."""

    def __init__(self, perception: Perception, tx: np.ndarray, rx: np.ndarray, n_vehicles: int):
        self._regions = perception.regions
        self._col0 = perception.region_col0
        self._px_area = perception.resolution_m**2
        self.region_area_m2 = perception.region_area_m2
        width = np.array([r.shape[1] for r in self._regions])
        lo = np.full(n_vehicles, np.iinfo(np.int64).max)
        hi = np.zeros(n_vehicles, np.int64)
        np.minimum.at(lo, rx, self._col0[tx])
        np.maximum.at(hi, rx, self._col0[tx] + width[tx])
        self._win0, self._win1 = lo, hi
        self._rows = perception.grid_shape[0]

    def _slice(self, rx: int, tx: int) -> slice:
        a = self._col0[tx] - self._win0[rx]
        return slice(a, a + self._regions[tx].shape[1])

    def empty(self, rx: int) -> np.ndarray:
        """A receiver's empty union raster."""
        return np.zeros((self._rows, max(int(self._win1[rx] - self._win0[rx]), 0)), bool)

    def gain(self, union: np.ndarray, rx: int, tx: int) -> float:
        """Area (m²) that sender ``tx``'s region adds to receiver ``rx``'s current ``union``."""
        new = self._regions[tx] & ~union[:, self._slice(rx, tx)]
        return float(np.count_nonzero(new)) * self._px_area

    def add(self, union: np.ndarray, rx: int, tx: int) -> None:
        """ORs sender ``tx``'s region into receiver ``rx``'s ``union`` in place."""
        union[:, self._slice(rx, tx)] |= self._regions[tx]

    def union_area(self, rx: int, senders) -> float:
        """I(S_rx) in m² for the given senders (each must be a candidate sender of ``rx``)."""
        senders = list(senders)
        if not senders:
            return 0.0
        if len(senders) == 1:
            return float(self.region_area_m2[senders[0]])
        union = self.empty(rx)
        for tx in senders:
            self.add(union, rx, tx)
        return float(np.count_nonzero(union)) * self._px_area

    def union_raster(self, rx: int, senders) -> tuple[int, np.ndarray]:
        """(first world-grid column, bool raster) of receiver ``rx``'s coverage, for plotting."""
        union = self.empty(rx)
        for tx in senders:
            self.add(union, rx, tx)
        return int(self._win0[rx]), union
