"""Classical codecs (pacp_eval.codecs) and evaluation folders (pacp_eval.data)."""

import warnings

import numpy as np
import pytest
from PIL import Image

from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import load_image
from pacp_codec.metrics import psnr
from pacp_eval import codecs as codecs_mod
from pacp_eval.folder import CODEC_NAMES
from pacp_eval.codecs import CODECS, select
from pacp_eval.data import load_eval_images

SAMPLE = "samples/cid22_val_0.png"


@pytest.fixture(scope="module")
def image():
    return load_image(SAMPLE)[:96, :128].copy()


@pytest.mark.parametrize("name", list(CODECS))
def test_codec_round_trip_real_bytes(name, image):
    codec = CODECS[name]
    if codec.missing():
        pytest.skip(codec.missing())
    low, high = codec.sweep[0], codec.sweep[-1]
    small, large = codec.encode(image, low), codec.encode(image, high)
    assert isinstance(small, bytes) and 0 < len(small) < len(large)
    decoded = codec.decode(large)
    assert decoded.shape == image.shape and decoded.dtype == np.uint8
    assert psnr(image, decoded) > psnr(image, codec.decode(small)) > 10


def test_cli_names_match_the_codec_registry():
    assert CODEC_NAMES == ("mae", *CODECS)


def test_select_skips_a_missing_codec_with_a_warning(monkeypatch):
    monkeypatch.setitem(CODECS, "webp", codecs_mod.ClassicalCodec(
        "webp", "WebP", "quality", (1,), None, None, lambda: "this Pillow was built without webp"))
    with pytest.warns(UserWarning, match="codec webp skipped"):
        chosen = select(["jpeg", "webp"])
    assert [c.name for c in chosen] == ["jpeg"]
    with pytest.raises(ConfigError, match="unknown codec"):
        select(["jpeg", "h264"])


def test_folder_with_mixed_sizes_greyscale_and_non_images(tmp_path, image):
    Image.fromarray(image).save(tmp_path / "a.png")
    Image.fromarray(image[:50, :70]).save(tmp_path / "b.png")
    Image.fromarray(image[..., 0]).save(tmp_path / "c_grey.png")
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        images, skipped = load_eval_images(tmp_path)
    assert [im.name for im in images] == ["a.png", "b.png", "c_grey.png"]
    assert (images[1].height, images[1].width) == (50, 70)
    assert any("greyscale" in n for n in images[2].notes)
    assert sorted(s["file"] for s in skipped) == ["broken.png", "notes.txt"]
    assert sum("skipped" in str(w.message) for w in caught) == 2
    with pytest.warns(UserWarning, match="skipped"):
        assert [im.name for im in load_eval_images(tmp_path, limit=1)[0]] == ["a.png"]


def test_empty_or_missing_folder_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="no image files"):
        load_eval_images(tmp_path)
    with pytest.raises(ConfigError, match="not a folder"):
        load_eval_images(tmp_path / "missing")
    (tmp_path / "x.png").write_bytes(b"junk")
    with pytest.warns(UserWarning), pytest.raises(ImageError, match="none of its image files"):
        load_eval_images(tmp_path)


QUALITY_CODECS = [name for name, c in CODECS.items() if c.param == "quality"]


@pytest.mark.parametrize("name", QUALITY_CODECS)
def test_fit_quality_takes_the_highest_quality_that_fits(name, image):
    """The file fits, one quality more does not; the same frame again from its quality costs 2 encodes."""
    codec = CODECS[name]
    if codec.missing():
        pytest.skip(codec.missing())
    budget = len(codec.encode(image, 40)) + 1
    fit = codecs_mod.fit_quality(codec, image, budget)
    assert fit.sent and fit.data == codec.encode(image, fit.quality) and len(fit.data) <= budget
    assert fit.quality >= 40 and len(codec.encode(image, fit.quality + 1)) > budget
    again = codecs_mod.fit_quality(codec, image, budget, start=fit.quality)
    assert (again.quality, again.data, again.encodes) == (fit.quality, fit.data, 2)
    from_below = codecs_mod.fit_quality(codec, image, budget, start=1)
    assert from_below.quality == fit.quality


def test_fit_quality_sends_nothing_when_no_quality_fits_and_the_top_when_all_do(image):
    codec = CODECS["webp"]
    none = codecs_mod.fit_quality(codec, image, 20)
    assert (none.sent, none.data, none.quality) == (False, None, None)
    top = codecs_mod.fit_quality(codec, image, 10**9, start=99)
    assert top.quality == codecs_mod.QUALITY_RANGE[1] and top.encodes == 2
    with pytest.raises(ConfigError, match="no quality setting"):
        codecs_mod.fit_quality(CODECS["jpeg2000"], image, 10**4)
