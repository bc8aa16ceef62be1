"""Reading images and videos: sizes checked from the header before any pixel is decoded, every failure an ImageError."""

from __future__ import annotations

import struct
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageFile

from pacp_codec.bitstream import MAX_SIDE
from pacp_codec.errors import ConfigError, ImageError
from pacp_codec.image import IMAGE_SUFFIXES, check_size, list_images, load_image

REPO = Path(__file__).resolve().parents[1]


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_bilevel_png(path: Path, width: int, height: int, second_idat_kind: bytes = b"IDAT") -> Path:
    """A valid all-black 1-bit PNG of any size, written without ever holding its pixels.

    Zero rows compress about 1000:1, so 20000 x 20000 is a 48 kB file that decodes to
    400 MB in Pillow (1.2 GB as RGB). The data is split over two chunks, the second
    of type ``second_idat_kind`` (anything but IDAT makes a file broken after its first chunk).
    """
    row = b"\0" * (1 + (width + 7) // 8)
    z = zlib.compressobj(9)
    data = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    half = len(data) // 2
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0))
                     + _chunk(b"IDAT", data[:half]) + _chunk(second_idat_kind, data[half:]) + _chunk(b"IEND", b""))
    return path


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    """20000 x 20000: beyond Pillow's own decompression-bomb limit (it raises in Image.open)."""
    return write_bilevel_png(tmp_path_factory.mktemp("bomb") / "bomb.png", 20000, 20000)


@pytest.fixture(scope="module")
def big(tmp_path_factory) -> Path:
    """12000 x 12000: within Pillow's limit (a warning), beyond the codec's 8192 px a side."""
    return write_bilevel_png(tmp_path_factory.mktemp("big") / "big.png", 12000, 12000)


@pytest.fixture
def no_decoding(monkeypatch):
    """Makes any decoding of pixels fail the test."""
    def load(self):
        raise AssertionError(f"pixels of a {self.size} image were decoded")

    monkeypatch.setattr(ImageFile.ImageFile, "load", load)


def test_oversized_images_are_refused_from_the_header(bomb, big, no_decoding):
    assert bomb.stat().st_size < 60_000
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nor does Pillow's DecompressionBombWarning escape
        with pytest.raises(ImageError, match=rf"bomb\.png: out of bounds \(1 to {MAX_SIDE} px a side\), refused before decoding"):
            load_image(bomb)
        with pytest.raises(ImageError, match=rf"big\.png: 12000x12000 is out of bounds \(1 to {MAX_SIDE} px a side\)"):
            load_image(big)


@pytest.mark.slow
def test_refusing_a_bomb_costs_no_memory(bomb):
    """Peak resident memory of a process refusing the bomb grows by well under the 400 MB its pixels take."""
    code = ("import resource, sys\n"
            "from pacp_codec.errors import ImageError\n"
            "from pacp_codec.image import load_image\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "try:\n    load_image(sys.argv[1])\nexcept ImageError:\n    pass\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)\n")
    proc = subprocess.run([sys.executable, "-c", code, str(bomb)], capture_output=True, text=True, check=True)
    assert int(proc.stdout) < 50 * 1024, proc.stdout  # KiB


@pytest.mark.slow
def test_encode_refuses_a_bomb_with_one_line(bomb, tmp_path):
    out = tmp_path / "o.pacp"
    proc = subprocess.run([sys.executable, "-m", "pacp_cli", "encode", str(bomb), str(out), "--lmbda", "0.01"],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bomb.png: out of bounds" in lines[0] and "refused before decoding" in lines[0], proc.stderr
    assert not list(tmp_path.iterdir())


def test_check_size_bounds():
    check_size(MAX_SIDE, MAX_SIDE, "x")
    for w, h in ((0, 8), (8, 0), (MAX_SIDE + 1, 8), (8, MAX_SIDE + 1)):
        with pytest.raises(ImageError, match=f"x: {w}x{h} is out of bounds"):
            check_size(w, h, "x")


def test_truncated_and_corrupt_images_are_image_errors(tmp_path):
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (64, 80, 3), dtype=np.uint8)).save(tmp_path / "full.jpg", quality=90)
    data = (tmp_path / "full.jpg").read_bytes()
    cases = {
        "truncated.jpg": data[: len(data) // 2],
        "header_only.jpg": data[:200],
        "empty.png": b"",
        "text.png": b"not an image",
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
    write_bilevel_png(tmp_path / "broken_chunk.png", 64, 64, second_idat_kind=b"\x00\x01\x02\x03")  # SyntaxError in Pillow
    assert load_image(write_bilevel_png(tmp_path / "fine.png", 64, 64)).shape == (64, 64, 3)
    for name in (*cases, "broken_chunk.png"):
        with pytest.raises(ImageError, match=rf"^{tmp_path / name}: not a readable image") as exc:
            load_image(tmp_path / name)
        assert "\n" not in str(exc.value)


def test_list_images_is_the_codecs(tmp_path):
    with pytest.raises(ConfigError, match="not a folder"):
        list_images(tmp_path / "none")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ConfigError, match="contains no image files"):
        list_images(tmp_path)
    for name in ("b.PNG", "a.jpg", "c.webp"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in list_images(tmp_path)] == ["a.jpg", "b.PNG", "c.webp"]
    assert {".png", ".jpg", ".tiff"} <= IMAGE_SUFFIXES


def test_folder_loaders_skip_oversized_images(big, tmp_path, no_decoding):
    """Evaluation/calibration and training folders read through load_image: a huge file is skipped, undecoded."""
    from pacp_eval.data import load_eval_images
    from pacp_training.data import load_image_tensors

    (tmp_path / "big.png").write_bytes(big.read_bytes())
    with pytest.raises(ImageError, match="none of its image files is readable"), pytest.warns(UserWarning, match="out of bounds"):
        load_eval_images(tmp_path)
    with pytest.raises(ConfigError, match="no usable image"), pytest.warns(UserWarning, match="out of bounds"):
        load_image_tensors(tmp_path)


def _write_video(path: Path, width: int, height: int, frames: int = 3) -> Path:
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (width, height))
    for i in range(frames):
        writer.write(np.full((height, width, 3), 40 * i, np.uint8))
    writer.release()
    return path


def test_videos_are_checked_before_reading(tmp_path, capsys):
    from pacp_cli.main import main
    from pacp_training.frames import read_frames

    assert sorted(read_frames(_write_video(tmp_path / "ok.avi", 32, 16), count=3)) == [0, 1, 2]
    with pytest.raises(ImageError, match=rf"wide\.avi: {MAX_SIDE + 8}x16 is out of bounds"):
        read_frames(_write_video(tmp_path / "wide.avi", MAX_SIDE + 8, 16))
    (tmp_path / "noise.mp4").write_bytes(np.random.default_rng(0).integers(0, 255, 5000, dtype=np.uint8).tobytes())
    (tmp_path / "text.avi").write_text("not a video")
    for name in ("noise.mp4", "text.avi"):
        with pytest.raises(ImageError, match=rf"{name}: not a video OpenCV can read"):
            read_frames(tmp_path / name)
        capsys.readouterr()
        assert main(["frames", str(tmp_path / name), str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not a video OpenCV can read" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
