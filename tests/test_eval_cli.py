"""``pacp eval`` and ``pacp demo`` end to end: every output file is written and parses; user errors exit 2."""

import base64
import csv
import io
import json
import re

import pytest
from PIL import Image

from pacp_cli.main import main
from pacp_eval.codecs import QUALITIES
from pacp_codec.image import load_image

OUTPUTS = ("rd.json", "rd.csv", "rd_psnr.png", "rd_msssim.png", "report.html")
LMBDAS = ["0.0018", "0.006", "0.02", "0.0932"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Two small RGB images of different sizes, a greyscale one under MS-SSIM's minimum, and a non-image."""
    folder = tmp_path_factory.mktemp("data")
    Image.fromarray(load_image("samples/cid22_val_1.png")[:176, :176]).save(folder / "a.png")
    Image.fromarray(load_image("samples/dashcam_060.png")[60:236, :208]).save(folder / "b.png")
    Image.fromarray(load_image("samples/dashcam_000.png")[:96, :128, 1]).save(folder / "c_grey.png")
    (folder / "README.txt").write_text("not an image")
    return folder


@pytest.fixture(scope="module")
def report(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "report"
    reference = tmp_path_factory.mktemp("ref") / "published.json"
    reference.write_text(json.dumps({"source": "test", "curves": {
        "someone's codec": {"bpp": [0.2, 0.5, 1.0, 2.0], "psnr_rgb": [28, 32, 36, 39],
                            "ms_ssim": [0.93, 0.97, 0.985, 0.992]}}}))
    with pytest.warns(UserWarning):
        rc = main(["eval", "--data", str(data), "--out", str(out), "--codecs", "mae", "jpeg", "webp",
                   "--lmbdas", *LMBDAS, "--reference", str(reference), "--crops", "1", "--precision", "fp32"])
    assert rc == 0
    return out


@pytest.mark.slow
def test_every_output_is_written_and_parses(report):
    assert sorted(p.name for p in report.iterdir()) == sorted(OUTPUTS)
    rd = json.loads((report / "rd.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert rd["format"] == "pacp-rd"
    assert set(rd["codecs"]) == {"mae", "jpeg", "webp"}
    assert [p["param"] for p in rd["codecs"]["mae"]["mean"]] == pytest.approx([float(x) for x in LMBDAS], rel=1e-6)
    assert len(rd["codecs"]["mae"]["points"]) == 3 * len(LMBDAS)
    assert rd["checkpoint"]["model_id"] and len(rd["checkpoint"]["sha256"]) == 64
    assert rd["checkpoint"]["precision"] == "fp32"
    assert rd["software"]["torch"] and rd["software"]["bjontegaard"]
    assert [s["file"] for s in rd["skipped"]] == ["README.txt"]
    grey = next(im for im in rd["images"] if im["name"] == "c_grey.png")
    assert any("greyscale" in n for n in grey["notes"]) and any("MS-SSIM undefined" in n for n in grey["notes"])
    assert all(p["ms_ssim"] is None for p in rd["codecs"]["jpeg"]["points"] if p["image"] == "c_grey.png")
    assert all(m["images"] == 3 and m["ms_ssim"] is not None for m in rd["codecs"]["jpeg"]["mean"])
    rows = {(r["metric"], r["anchor"], r["test"]) for r in rd["bd"]}
    assert ("psnr", "jpeg", "webp") in rows and ("ms_ssim_db", "mae", "jpeg") in rows
    assert rd["reference"]["source"] == "test"
    published = [r for r in rd["bd"] if r["published"]]
    assert {(r["metric"], r["anchor"], r["test"]) for r in published} == {
        (m, "someone's codec", t) for m in ("psnr", "ms_ssim_db") for t in ("mae", "jpeg", "webp")}
    for r in published:  # a delta, or the words that say why not
        assert (r["bd_rate"] is not None and r["bd_rate_overlap"] > 0) or "share no quality range" in r["note"]
        assert (r["bd_rate_overlap"] >= 0.75) == ("BD-rate over" not in r["note"] and "BD-rate undefined" not in r["note"])

    with open(report / "rd.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len([r for r in table if r["image"] != "mean"]) == 3 * (len(LMBDAS) + 2 * len(QUALITIES))  # jpeg, webp
    assert {r["codec"] for r in table if r["image"] == "mean"} == {"mae", "jpeg", "webp"}
    assert all(float(r["bpp"]) > 0 for r in table)

    for name in ("rd_psnr.png", "rd_msssim.png"):
        with Image.open(report / name) as img:
            assert img.format == "PNG" and img.width > 400


def test_factorized_codes_the_same_pixels_in_more_bits(report, data, tmp_path):
    """``--factorized``: the MAE without its context tables (version 2), the same λ, PSNR and MS-SSIM, more bytes."""
    out = tmp_path / "factorized"
    with pytest.warns(UserWarning):
        assert main(["eval", "--data", str(data), "--out", str(out), "--codecs", "mae", "--lmbdas", *LMBDAS,
                     "--crops", "0", "--precision", "fp32", "--factorized"]) == 0
    context, factorized = (json.loads((d / "rd.json").read_text()) for d in (report, out))
    assert (context["checkpoint"]["coder"], factorized["checkpoint"]["coder"]) == ("context", "factorized")
    assert context["checkpoint"]["model_id"] != factorized["checkpoint"]["model_id"]
    pairs = list(zip(context["codecs"]["mae"]["points"], factorized["codecs"]["mae"]["points"], strict=True))
    for c, f in pairs:
        assert (c["image"], c["param"], c["psnr"], c["ms_ssim"]) == (f["image"], f["param"], f["psnr"], f["ms_ssim"])
        assert c["bytes"] < f["bytes"]


def test_report_html_is_self_contained(report):
    page = (report / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    sources = re.findall(r"src='([^']*)'", page)
    assert len(sources) == 2 + 3  # two plots, one row of crops (original, MAE, JPEG)
    for src in sources:
        assert src.startswith("data:image/png;base64,")
        Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).verify()
    assert "http://" not in page and "https://" not in page
    assert "published elsewhere" in page and "BD-rate" in page
    assert "Against the published curves" in page and "someone&#x27;s codec [published]" in page
    assert "You can silence" not in page


def _error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pacp {argv[0]}: error: "), err
    return err[0]


def test_user_errors_exit_2_with_one_line(tmp_path, capsys, data):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no image files" in _error(capsys, ["eval", "--data", str(empty), "--out", str(tmp_path / "o")])
    assert "not a folder" in _error(capsys, ["eval", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert "unknown codec" in _error(capsys, ["eval", "--data", str(data), "--out", str(tmp_path / "o"), "--codecs", "h265"])
    assert "no such reference R-D file" in _error(capsys, ["eval", "--data", str(data), "--out", str(tmp_path / "o"),
                                                "--codecs", "jpeg", "--reference", str(tmp_path / "missing.json")])
    assert "--lmbdas" in _error(capsys, ["eval", "--data", str(data), "--out", str(tmp_path / "o"),
                                         "--codecs", "jpeg", "--lmbdas", "0.01"])
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_demo_writes_decoded_images_table_and_report(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "PSNR" in printed and "MS-SSIM" in printed and "report.html" in printed
    assert all((out / name).is_file() for name in OUTPUTS)
    decoded = sorted((out / "decoded").iterdir())
    assert len(decoded) == 6 * 4
    json.loads((out / "rd.json").read_text())
