"""The context model's integer arithmetic (:mod:`pacp_codec.context`), compiled with numba: the one place it lives.

The encoder, the stage-wise decoder and the fit all take a symbol's context
value, bin and prediction from these functions, so the three cannot drift
apart. Everything is int64 arithmetic on integer arrays (numba's integer
operations are those of C: no float, so the same result on every machine).

A block's *features* are one int64 array (PLANES, C + 1, P) over its C
channels and P positions (row C is zero, the row of a missing reference):
``BOX`` the 3x3 sums of ``a = min(|ŷ|, CLIP)``, ``VALUE`` ``a``, ``SIGNED``
``clip(ŷ, ±CLIP)``, ``ENERGY`` the energy of the channels before the
channel's group, ``OWN`` and ``OWN_SIGNED`` the sums of ``a`` and of the
clipped values over the four edge neighbours. Tables are a band's: ``refs``
(C, REFERENCES) the reference rows (C: none), ``weights`` (C, KINDS,
FEATURES), ``mean_weights`` (C, KINDS, MEAN_FEATURES), ``thresholds`` (C,
KINDS, K-1), all int64.

The entry points are compiled for exactly their argument types at import
(from numba's cache in ``__pycache__`` after the first time on a machine), so
a process that forks decoder children has them compiled already, and no call
can start a compilation. They release the GIL.
"""

from __future__ import annotations

import numba
import numpy as np

BOX, VALUE, SIGNED, ENERGY, OWN, OWN_SIGNED = range(6)
PLANES = 6
#: Magnitudes above this count as this much in a context, signed values are clipped to ±this.
CLIP = 255
#: A channel's share of the energy feature: min(|ŷ|, ENERGY_CLIP).
ENERGY_CLIP = 3
#: Reference channels per channel.
REFERENCES = 6
#: μ's fixed point: the mean weights are 2^MEAN_SHIFT per unit.
MEAN_SHIFT = 10
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1

_jit = numba.njit(cache=True, nogil=True)
_i8 = numba.int64
_vector, _matrix, _cube = numba.int64[::1], numba.int64[:, ::1], numba.int64[:, :, ::1]


def _entry(*arguments, returns=numba.void):
    """An entry point, compiled (or loaded from the cache) at import for exactly these argument types: a caller
    passing others gets numba's TypeError at once, never a compilation of seconds in a decoder child."""
    return numba.njit(returns(*arguments), cache=True, nogil=True)


@_jit
def _values_and_means(features, c, kind, positions, refs, weights, mean_weights, values, means):
    """Writes channel ``c``'s context values ``v = w·scale + w0`` (clipped to int32) and predictions
    ``μ = (m·mean + m0 + 2^(MEAN_SHIFT-1)) >> MEAN_SHIFT`` at ``positions`` for anchor ``kind`` (0: anchors, whose
    own-channel features are not known yet and count as 0) into ``values`` and ``means`` (len(positions),)."""
    w, m = weights[c, kind], mean_weights[c, kind]
    values[:] = w[w.size - 1]
    means[:] = m[m.size - 1] + (1 << (MEAN_SHIFT - 1))
    for j in range(REFERENCES):
        box, value, signed = features[BOX, refs[c, j]], features[VALUE, refs[c, j]], features[SIGNED, refs[c, j]]
        for k in range(positions.size):
            p = positions[k]
            values[k] += w[j] * box[p] + w[REFERENCES + j] * value[p]
            means[k] += m[j] * signed[p]
    energy, own, own_signed = features[ENERGY, c], features[OWN, c], features[OWN_SIGNED, c]
    for k in range(positions.size):
        p = positions[k]
        v = values[k] + w[2 * REFERENCES] * energy[p]
        if kind == 1:
            v += w[2 * REFERENCES + 1] * own[p]
            means[k] += m[REFERENCES] * own_signed[p]
        values[k] = min(max(v, _INT32_MIN), _INT32_MAX)
        means[k] >>= MEAN_SHIFT


@_entry(_cube, _vector, _i8, _vector, _matrix, _cube, _cube, _vector, _vector)
def context_values(features, channels, kind, positions, refs, weights, mean_weights, values, means):
    """Writes ``channels``' context values and predictions at ``positions`` into ``values`` and ``means``
    (channel i's at i·len(positions) + k): what the fit draws its bin edges from."""
    n = positions.size
    for i in range(channels.size):
        _values_and_means(features, channels[i], kind, positions, refs, weights, mean_weights,
                          values[i * n : (i + 1) * n], means[i * n : (i + 1) * n])


@_entry(_cube, _vector, _i8, _vector, _matrix, _cube, _cube, _cube, _i8, _vector, _vector)
def context_bins(features, channels, kind, positions, refs, weights, mean_weights, thresholds, shift, bins, means):
    """Writes ``channels``' bins plus ``i·shift`` (i the channel's index in ``channels``) and predictions at
    ``positions`` into ``bins`` and ``means`` (channel i's at i·len(positions) + k). A bin is the number of the
    channel's thresholds ≤ its context value (numpy's ``searchsorted(side="right")`` on sorted thresholds)."""
    n = positions.size
    values = np.empty(n, dtype=np.int64)
    for i in range(channels.size):
        _values_and_means(features, channels[i], kind, positions, refs, weights, mean_weights, values,
                          means[i * n : (i + 1) * n])
        edges, out = thresholds[channels[i], kind], bins[i * n : (i + 1) * n]
        out[:] = i * shift
        for t in range(edges.size):
            for k in range(n):
                out[k] += edges[t] <= values[k]


@_jit
def _neighbour_sums(features, c, width):
    """OWN and OWN_SIGNED of channel ``c`` from its VALUE and SIGNED planes (zero outside), at every position."""
    value, signed = features[VALUE, c], features[SIGNED, c]
    height = value.size // width
    for y in range(height):
        for x in range(width):
            p = y * width + x
            a = s = 0
            if y > 0:
                a, s = a + value[p - width], s + signed[p - width]
            if y + 1 < height:
                a, s = a + value[p + width], s + signed[p + width]
            if x > 0:
                a, s = a + value[p - 1], s + signed[p - 1]
            if x + 1 < width:
                a, s = a + value[p + 1], s + signed[p + 1]
            features[OWN, c, p], features[OWN_SIGNED, c, p] = a, s


@_jit
def _box_sums(features, c, width):
    """BOX of channel ``c`` from its VALUE plane (zero outside): sums over 3 columns, then over 3 rows."""
    value, box = features[VALUE, c], features[BOX, c]
    size = value.size
    rows = np.empty(size, dtype=np.int64)
    for p in range(0, size, width):
        for x in range(width):
            rows[p + x] = value[p + x] + (value[p + x - 1] if x > 0 else 0) + (value[p + x + 1] if x + 1 < width else 0)
    for p in range(size):
        box[p] = rows[p] + (rows[p - width] if p >= width else 0) + (rows[p + width] if p + width < size else 0)


@_entry(_cube, _matrix, _vector, _vector, _vector, _i8, _vector, _i8, _vector, _vector)
def place_stage(features, symbols, energy, group, following, kind, positions, width, residuals, means):
    """The decoder's update after one stage: ``group``'s symbols of ``kind`` at ``positions`` are
    ``residuals + means`` (channel i's at i·len(positions) + k), written into ``symbols`` (C, P) and
    ``features``. After the anchors (kind 0), the group's OWN features (at every position; the others' are what
    is read); after the others (kind 1), its BOX planes, and the running ``energy`` (P,) of the groups decoded so
    far is added to and given to the ``following`` group's channels."""
    n = positions.size
    for i in range(group.size):
        c = group[i]
        for k in range(n):
            value = residuals[i * n + k] + means[i * n + k]
            symbols[c, positions[k]] = value
            features[VALUE, c, positions[k]] = min(abs(value), CLIP)
            features[SIGNED, c, positions[k]] = min(max(value, -CLIP), CLIP)
    for i in range(group.size):
        if kind == 0:
            _neighbour_sums(features, group[i], width)
        else:
            _box_sums(features, group[i], width)
            for p in range(energy.size):
                energy[p] += min(features[VALUE, group[i], p], ENERGY_CLIP)
    if kind == 1:
        for i in range(following.size):
            features[ENERGY, following[i]] = energy


@_entry(_matrix, _vector, _i8, _i8, _vector, _vector, returns=_cube)
def block_features(symbols, order, group, width, anchors, others):
    """The features (PLANES, C + 1, P) of a fully known block's ``symbols`` (C, P): what the decoder's
    :func:`place_stage` has built when it has decoded them all (channels in ``order``, ``group`` at a time)."""
    c, size = symbols.shape
    features = np.zeros((PLANES, c + 1, size), dtype=np.int64)
    known = np.zeros((c, size), dtype=np.int64)
    energy = np.zeros(size, dtype=np.int64)
    for start in range(0, c, group):
        channels = order[start : start + group]
        following = order[start + group : start + 2 * group]
        for kind in range(2):
            positions = anchors if kind == 0 else others
            values = np.empty(channels.size * positions.size, dtype=np.int64)
            for i in range(channels.size):
                for k in range(positions.size):
                    values[i * positions.size + k] = symbols[channels[i], positions[k]]
            place_stage(features, known, energy, channels, following, kind, positions, width, values,
                        np.zeros_like(values))
    return features


@_entry(_matrix, _vector, _i8, _i8, _vector, _vector, _matrix, _cube, _cube, _cube,
        returns=numba.types.UniTuple(_matrix, 2))
def block_contexts(symbols, order, group, width, anchors, others, refs, weights, mean_weights, thresholds):
    """Bins and residuals ``ŷ - μ`` (C, P) of a fully known block's ``symbols`` (C, P): the encoder's view, all at
    once, of what the decoder finds stage by stage."""
    features = block_features(symbols, order, group, width, anchors, others)
    c = symbols.shape[0]
    bins, residuals = np.empty_like(symbols), np.empty_like(symbols)
    for kind in range(2):
        positions = anchors if kind == 0 else others
        n = positions.size
        kind_bins, means = np.empty(c * n, dtype=np.int64), np.empty(c * n, dtype=np.int64)
        context_bins(features, np.arange(c), kind, positions, refs, weights, mean_weights, thresholds, 0, kind_bins,
                     means)
        for i in range(c):
            for k in range(n):
                bins[i, positions[k]] = kind_bins[i * n + k]
                residuals[i, positions[k]] = symbols[i, positions[k]] - means[i * n + k]
    return bins, residuals
