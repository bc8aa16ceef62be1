"""pacp encode/decode of many files in one call: one model load, one line per file, stop at the first bad file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pacp_cli.main import main
from pacp_codec.codec import Codec
from pacp_codec.image import load_image
from pacp_codec.lambda_table import RateTargetWarning

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


@pytest.fixture(scope="module")
def fp32_codec() -> Codec:
    return Codec.from_checkpoint(precision="fp32")


@pytest.fixture
def model_loads(monkeypatch) -> list[str]:
    """The checkpoints that Codec.from_checkpoint loads during the test."""
    loads, load = [], Codec.from_checkpoint.__func__

    def counted(cls, path=None, precision="auto"):
        loads.append(path)
        return load(cls, path, precision)

    monkeypatch.setattr(Codec, "from_checkpoint", classmethod(counted))
    return loads


def small_images(folder: Path, names: list[str]) -> list[Path]:
    """Copies of the sample images cid22_val_0/1 (320x320) under ``names``, alternately."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / name for name in names]
    for k, path in enumerate(paths):
        shutil.copy(SAMPLES / f"cid22_val_{k % 2}.png", path)
    return paths


def error_line(err: str) -> str:
    """The one line of ``err`` (captured stderr) that is not a warning."""
    lines = [line for line in err.strip().splitlines() if not line.startswith("warning:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.slow
def test_many_images_and_a_folder_encode_and_decode_in_one_call_each(tmp_path, capsys, model_loads, fp32_codec):
    a, b = small_images(tmp_path / "in", ["a.png", "b.png"])
    c, d = small_images(tmp_path / "in" / "more", ["c.png", "d.jpg"])
    (tmp_path / "in" / "more" / "notes.txt").write_text("not an image")
    out, decoded = tmp_path / "out", tmp_path / "decoded"
    assert main(["encode", str(a), str(b), str(tmp_path / "in" / "more"), str(out), "--lmbda", "0.01",
                 "--precision", "fp32"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [str(out / f"{n}.pacp") for n in "abcd"]
    assert all("bytes" in line and "320x320" in line for line in lines)
    for source, name in zip((a, b, c, d), "abcd"):  # the same file as the one-image API writes
        assert (out / f"{name}.pacp").read_bytes() == fp32_codec.compress(load_image(source), 0.01)
    assert main(["decode", str(out), str(decoded), "--precision", "fp32"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"{decoded / n}.png: 320x320 decoded from {out / n}.pacp" for n in "abcd"]
    for name in "abcd":
        expected = fp32_codec.decompress((out / f"{name}.pacp").read_bytes())
        assert (load_image(decoded / f"{name}.png") == expected).all()
    assert len(model_loads) == 2  # once per call


def test_a_folder_is_a_batch_and_an_existing_folder_is_where_one_output_goes(tmp_path, capsys):
    small_images(tmp_path / "in", ["x.png"])
    assert main(["encode", str(tmp_path / "in"), str(tmp_path / "out"), "--lmbda", "0.01"]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["x.pacp"]
    assert main(["decode", str(tmp_path / "out" / "x.pacp"), str(tmp_path / "one.png")]) == 0  # one file: OUT is the image
    assert load_image(tmp_path / "one.png").shape == (320, 320, 3)
    assert main(["decode", str(tmp_path / "out" / "x.pacp"), str(tmp_path / "in")]) == 0  # ... or an existing folder
    assert load_image(tmp_path / "in" / "x.png").shape == (320, 320, 3)


def test_encoding_stops_at_the_first_bad_image_after_writing_the_good_ones(tmp_path, capsys):
    a, bad, c = small_images(tmp_path / "in", ["a.png", "b.png", "c.png"])
    bad.write_text("not an image")
    out = tmp_path / "out"
    assert main(["encode", str(a), str(bad), str(c), str(out), "--lmbda", "0.01"]) == 2
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].startswith(f"{out / 'a.pacp'}: ")
    line = error_line(captured.err)
    assert line.startswith("pacp encode: error: ") and f"{bad}: not a readable image" in line
    assert sorted(p.name for p in out.iterdir()) == ["a.pacp"]  # complete, and no temporary file left
    assert main(["decode", str(out / "a.pacp"), str(tmp_path / "a.png")]) == 0


def test_decoding_stops_at_the_first_bad_file_after_writing_the_good_ones(tmp_path, capsys, codec, sample_image):
    files = tmp_path / "in"
    files.mkdir()
    data = codec.compress(sample_image[:48, :64].copy(), 0.01)
    (files / "x.pacp").write_bytes(data)
    (files / "y.pacp").write_bytes(data[:-5])
    (files / "z.pacp").write_bytes(data)
    out = tmp_path / "out"
    assert main(["decode", str(files), str(out)]) == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith("pacp decode: error: ") and f"{files / 'y.pacp'}: " in line and "truncated" in line
    assert sorted(p.name for p in out.iterdir()) == ["x.png"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["{in}/a.png", "{in}/sub/a.png", "{out}"], "would both be written to {out}/a.pacp"),
        (["{in}/a.png", "{in}/sub/a.png", "{in}/b.png"], "{in}/b.png: exists and is not a folder"),
        (["{in}/a.png", "{in}/none.png", "{out}"], "{in}/none.png: no such file or folder"),
        (["{in}/empty", "{out}"], "{in}/empty: contains no image files"),
    ],
)
def test_batch_errors_before_any_file_is_coded(tmp_path, capsys, model_loads, args, message):
    folder = tmp_path / "in"
    small_images(folder, ["a.png", "b.png"])
    small_images(folder / "sub", ["a.png"])
    (folder / "empty").mkdir()
    names = {"in": folder, "out": tmp_path / "out"}
    assert main(["encode", *[a.format(**names) for a in args], "--lmbda", "0.01"]) == 2
    assert message.format(**names) in error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists() and model_loads == []


def test_decode_of_a_folder_without_pacp_files_is_an_error(tmp_path, capsys):
    small_images(tmp_path / "in", ["a.png"])
    assert main(["decode", str(tmp_path / "in"), str(tmp_path / "out")]) == 2
    assert "contains no .pacp files" in error_line(capsys.readouterr().err)


def test_a_warning_in_a_batch_names_its_image_each_time(tmp_path, capsys):
    a, b = small_images(tmp_path / "in", ["a.png", "b.png"])
    with pytest.warns(RateTargetWarning) as record:  # above the shipped λ table's top: clamped
        assert main(["encode", str(a), str(b), str(tmp_path / "out"), "--bpp", "50"]) == 0
    messages = [str(w.message) for w in record if w.category is RateTargetWarning]
    assert [m.split(": ")[0] for m in messages] == [str(a), str(b)]
