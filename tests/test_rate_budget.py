"""compress_to_budget: a file never larger than its budget; exact mode within 3 % under it; the ends of the range."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from pacp_codec.codec import Codec
from pacp_codec.rate_control import BUDGET_TOLERANCE, compress_to_budget, load_table_for, search_range


@pytest.fixture(scope="module")
def crop(sample_image):
    return np.ascontiguousarray(sample_image[:128, :128])


@pytest.fixture(scope="module")
def table(codec, crop):
    """A table measured on the crop itself, short of the model's ends."""
    from pacp_codec.rate_control import build_table

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "points left out of the λ table")
        return build_table(codec, [crop], list(np.geomspace(*codec.lmbda_range, 7))[1:-1])


@pytest.fixture(scope="module")
def ends(codec, crop, table):
    """The crop's smallest and largest file (bytes) that rate control makes with the table: at the model's
    smallest λ and at the table's top."""
    lo, hi = search_range(codec, table)
    return len(codec.compress(crop, lo)), len(codec.compress(crop, hi))


@pytest.mark.parametrize("where", [0.2, 0.5, 0.8])
def test_exact_mode_fills_the_budget_to_within_3_percent_and_never_exceeds(codec, crop, table, ends, where):
    small, large = ends
    budget = int(small + where * (large - small))
    res = compress_to_budget(codec, crop, budget, exact=True, lut=table)
    assert res.mode == "exact" and res.fits and res.reached
    assert (1 - BUDGET_TOLERANCE) * budget <= res.size <= budget
    assert codec.read_header(res.data).lmbda == pytest.approx(res.lmbda, rel=1e-6)


def test_exact_mode_needs_no_table(codec, crop, ends):
    small, large = ends
    res = compress_to_budget(codec, crop, (small + large) // 2, exact=True, lut=None)
    assert res.fits and res.reached


@pytest.mark.parametrize("where", [0.2, 0.5, 0.8])
def test_table_mode_never_exceeds(codec, crop, table, ends, where):
    small, large = ends
    budget = int(small + where * (large - small))
    res = compress_to_budget(codec, crop, budget, exact=False, lut=table)
    assert res.mode == "table" and res.fits and res.size <= budget and res.encodes >= 1


def test_the_ends_of_the_range(codec, crop, table, ends):
    small, large = ends
    above = compress_to_budget(codec, crop, 3 * large, exact=True, lut=table)  # more than the top quality needs
    assert above.fits and not above.reached and above.lmbda == pytest.approx(table.lmbda_range[1], rel=1e-6)
    assert search_range(codec, table) == (codec.check_lmbda(codec.lmbda_range[0]), codec.check_lmbda(table.lmbda_range[1]))
    # a model without a table (not loaded from a file: none beside it) searches its whole trained range
    bare = Codec(codec.model)
    above = compress_to_budget(bare, crop, 3 * len(codec.compress(crop, codec.lmbda_range[1])), exact=True, lut=None)
    assert above.fits and above.lmbda == pytest.approx(codec.lmbda_range[1], rel=1e-6)
    # the shipped table beside the checkpoint is cut below the model's top λ, and the search stops there
    shipped = compress_to_budget(codec, crop, 3 * len(codec.compress(crop, codec.lmbda_range[1])), exact=True, lut=None)
    top = load_table_for(codec).lmbda_range[1]
    assert top < codec.lmbda_range[1] and shipped.lmbda == pytest.approx(top, rel=1e-6)
    below = compress_to_budget(codec, crop, small // 2, exact=True, lut=table)  # less than the smallest file
    assert not below.fits and below.lmbda == pytest.approx(codec.lmbda_range[0], rel=1e-6)
    below = compress_to_budget(codec, crop, small // 2, exact=False, lut=table)
    assert not below.fits and below.lmbda == pytest.approx(codec.lmbda_range[0], rel=1e-6)
    with pytest.raises(ValueError, match="positive number of bytes"):
        compress_to_budget(codec, crop, 0)


def test_memory_of_the_last_frame_lowers_the_encodes_of_the_next(codec, sample_image):
    """Consecutive frames (a crop moving 2 px a frame) at a budget the shipped table misjudges for them: started
    from the last frame's λ and size, exact mode fills every budget with fewer encodes than started cold, and
    table mode comes closer to the budget than the table alone; no file is ever over."""
    frames = [np.ascontiguousarray(sample_image[40 + 2 * k:168 + 2 * k, 100 + 2 * k:228 + 2 * k]) for k in range(5)]
    budget = len(codec.compress(frames[0], 0.01))

    def run(exact: bool, memory: bool) -> list:
        results, last = [], None
        for f in frames:
            last = compress_to_budget(codec, f, budget, exact=exact, last=last if memory else None)
            results.append(last)
        assert all(r.fits for r in results)
        return results[1:]

    cold, warm = run(True, False), run(True, True)
    assert all(r.reached for r in warm)
    assert sum(r.encodes for r in warm) < sum(r.encodes for r in cold), ([r.encodes for r in cold], [r.encodes for r in warm])
    table_cold, table_warm = run(False, False), run(False, True)
    assert np.mean([r.fill for r in table_warm]) > np.mean([r.fill for r in table_cold])
