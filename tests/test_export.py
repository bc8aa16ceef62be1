"""``pacp export``: exported modules compute the codec bit for bit, and the standalone scripts,
run where pacp cannot be imported, write pacp's bytes and decode pacp's pixels.

The fast tests build the modules and the scripts' parts in this process; those marked slow
write a whole export with the command (about 30 s here) and run its scripts in isolated
processes.
"""

from __future__ import annotations

import io
import json
import os
import struct
import subprocess
import sys
import sysconfig
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from pacp_codec import bitstream
from pacp_codec.errors import PacpError
from pacp_codec.export import (
    MODULES_PACKAGE, SCRIPTS, STANDALONE_MODULES, TEMPLATES, build_modules, entropy_arrays, load_scripts, write_scripts,
)

REPO = Path(__file__).resolve().parents[1]
# PyTorch 2.14 marks TorchScript deprecated; the export writes it on purpose (and torch.export programs beside it)
pytestmark = pytest.mark.filterwarnings(r"ignore:`torch\.jit\.\w+` is deprecated:FutureWarning")



def recrc(d: bytes) -> bytes:
    """``d`` with its CRC-32 trailer recomputed, so that a damaged header passes the checksum."""
    return d[:-4] + struct.pack(">I", zlib.crc32(d[:-4]))

def _jit_roundtrip(module):
    buffer = io.BytesIO()
    torch.jit.save(torch.jit.script(module), buffer)
    buffer.seek(0)
    return torch.jit.load(buffer)


@pytest.fixture(scope="module")
def scripts(tmp_path_factory):
    """The scripts' (standalone_decode, standalone_encode) modules, beside the pacp modules copied for them."""
    folder = tmp_path_factory.mktemp("scripts")
    write_scripts(folder)
    return load_scripts(folder)


@pytest.fixture(scope="module")
def exported_modules(codec):
    return {name: _jit_roundtrip(module) for name, module in build_modules(codec.model).items()}


@pytest.mark.parametrize("size", [(32, 48), (80, 16)])
def test_scripted_modules_compute_the_codec_bit_for_bit(codec, exported_modules, size):
    """Saved and loaded TorchScript modules against the codec's eager transforms, at two sizes and a batch of two λ."""
    model = codec.model
    torch.manual_seed(0)
    x = torch.rand(2, 3, *size).contiguous(memory_format=torch.channels_last)
    lmbda = torch.tensor([model.config.lmbda_min, 0.01], dtype=torch.float32)
    with torch.no_grad():
        y, gain = model.analysis(x, lmbda)
        y2, gain2 = exported_modules["analysis"](x, lmbda)
        assert torch.equal(y, y2) and torch.equal(gain, gain2)
        y_hat = torch.round(y)
        x_hat = model.synthesis(y_hat.contiguous(memory_format=torch.channels_last), lmbda)
        assert torch.equal(x_hat, exported_modules["synthesis"](y_hat, lmbda))
        one = lmbda[1:]
        assert torch.equal(model.latent_gain(0.01), exported_modules["latent_gain"](one))


def test_quantized_cdf_is_compressais():
    """The numpy port of CompressAI's pmf_to_quantized_cdf (what the standalone scripts quantise the CDFs with), on
    pmfs with empty bins (the stealing) and without."""
    from compressai._CXX import pmf_to_quantized_cdf

    from pacp_codec.entropy_tables import quantized_cdf

    rng = np.random.default_rng(1)
    cases = [np.array([1e-9, 0.5, 0.5, 1e-9]), np.array([0.25, 0.25, 0.5]), np.array([1.0, 0.0, 0.0, 0.0, 1e-6])]
    for n in (3, 40, 700):
        p = rng.random(n) ** 8
        p[rng.random(n) < 0.3] = 0
        p[0] += 1e-3
        cases.append(p / p.sum())
        cases.append(np.exp(-0.5 * np.linspace(-12, 12, n) ** 2))
    for p in cases:
        p = p.astype(np.float32)
        assert quantized_cdf(p, 16).tolist() == pmf_to_quantized_cdf(p.tolist(), 16)
    with pytest.raises(PacpError, match="invalid probability"):
        quantized_cdf(np.array([0.5, -0.1], dtype=np.float32), 16)


def test_tables_and_offsets_are_the_codecs(codec, scripts, tmp_path):
    """The scripts' entropy model, read from entropy_model.npz, gives the codec's scales, offsets and tables."""
    decode, _ = scripts
    model = codec.model
    eb = model.entropy_bottleneck
    lo, hi = model.lmbda_range
    lambdas = [bitstream.float32(v) for v in np.geomspace(lo, hi, 4)]
    np.savez_compressed(tmp_path / "entropy_model.npz", **entropy_arrays(model, lambdas[:2]))
    entropy = decode.EntropyModel(tmp_path / "entropy_model.npz")
    with np.load(tmp_path / "entropy_model.npz") as npz:
        reference = {name: npz[name] for name in npz.files}
    with torch.no_grad():
        for j, lmbda in enumerate(lambdas):
            gain = model.latent_gain(lmbda)[-1]
            s = entropy.coding_scale(gain)
            assert torch.equal(s, eb.coding_scale(gain))
            assert torch.equal(entropy.symbol_offsets(s), eb._symbol_offsets(gain))
            tables = entropy.tables(s)
            assert tables == eb.tables(gain)
            if j < 2:  # the reference tables and gains in the file are the codec's
                length = reference[f"reference{j}_cdf_length"]
                assert reference[f"reference{j}_cdf"].tolist() == tables[0] and length.tolist() == tables[1]
                assert np.array_equal(reference["reference_gain"][j], gain.reshape(-1).numpy())
    for size in ((1, 1), (3, 5), (17, 30)):
        assert entropy.stream_channels(size) == eb.stream_channels(size)
        assert entropy.indexes(size) == eb._indexes(size)


def test_export_of_a_bad_checkpoint_is_one_line(tmp_path, capsys):
    """A corrupt checkpoint, one of another architecture and a foreign file: one line, status 2, nothing written."""
    from safetensors.torch import save_file

    from pacp_cli.main import main
    from pacp_codec.checkpoint import MODEL_FORMAT
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder

    small = ModulatedAutoencoder(MAEConfig(N=8, M=4, hidden=4))
    other_architecture = tmp_path / "other_architecture.safetensors"
    save_file({k: v.contiguous() for k, v in small.state_dict().items()}, str(other_architecture),
              metadata={"format": MODEL_FORMAT, "config": json.dumps(MAEConfig().to_dict())})
    foreign = tmp_path / "foreign.safetensors"
    save_file({"conv.weight": torch.zeros(3, 3)}, str(foreign))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x80\x02garbage" * 10)
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(other_architecture.read_bytes()[:1000])
    expected = {other_architecture: "weights do not fit", foreign: "not a pacp model file",
                corrupt: "not a loadable training checkpoint", truncated: "unreadable model file"}
    for checkpoint, message in expected.items():
        assert main(["export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and err.startswith("pacp export: error:"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in expected)


def test_export_refuses_a_folder_it_would_overwrite(tmp_path, capsys):
    from pacp_cli.main import main

    (tmp_path / "file").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    for out, message in ((tmp_path / "file", "not a folder"), (tmp_path / "full", "not an empty folder or a pacp export")):
        assert main(["export", "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    assert (tmp_path / "full" / "keep.txt").read_text() == "x"


def test_failed_export_leaves_nothing_behind(codec, tmp_path, monkeypatch):
    """An error while writing (here: in torch.export) removes the temporary folder; DIR never appears."""
    import pacp_codec.export as export

    def fail(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(export, "_programs", fail)
    with pytest.raises(RuntimeError, match="simulated"):
        export.write_export(codec.model, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------
# A whole export, and its scripts in isolated processes


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory):
    """The shipped model's export, written by the command."""
    from pacp_cli.main import main

    out = tmp_path_factory.mktemp("export") / "mae"
    assert main(["export", "--out", str(out)]) == 0
    return out


def _isolated(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -S ARGS`` with only site-packages on the path (no .pth files, so no editable pacp), outside the repository."""
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "PYTHONPATH": sysconfig.get_paths()["purelib"],
           "OMP_NUM_THREADS": "1", "HOME": str(cwd)}
    return subprocess.run([sys.executable, "-S", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_cli_export_writes_what_the_manifest_says(export_dir, codec):
    from pacp_codec.export import EXPORT_FORMAT, FILES, _sha256

    manifest = json.loads((export_dir / "MANIFEST.json").read_text())
    assert manifest["format"] == EXPORT_FORMAT
    assert manifest["model_id"] == codec.model_id.hex()
    assert manifest["stride"] == bitstream.STRIDE and manifest["bitstream"]["version"] == bitstream.VERSION
    assert manifest["lmbda_range"] == [bitstream.float32(v) for v in codec.lmbda_range]
    assert manifest["source"] == "pacp_codec/pretrained/mae_default.safetensors"
    assert sorted(p.name for p in export_dir.iterdir()) == sorted({*(name.split("/")[0] for name in FILES), "MANIFEST.json"})
    for name, entry in manifest["files"].items():
        assert _sha256(export_dir / name) == entry["sha256"] and (export_dir / name).stat().st_size == entry["bytes"]
    for script in SCRIPTS:
        assert (export_dir / script).read_bytes() == (TEMPLATES / script).read_bytes()
        assert os.access(export_dir / script, os.X_OK)
    for name in STANDALONE_MODULES:  # pacp's own modules, not twins
        assert (export_dir / MODULES_PACKAGE / name).read_bytes() == (REPO / "pacp_codec" / name).read_bytes()
    # only what the manifest lists: no caches the self-check's run of the scripts left (numba's, Python's)
    assert sorted(p.name for p in (export_dir / MODULES_PACKAGE).iterdir()) == sorted(
        name.split("/")[1] for name in FILES if name.startswith(MODULES_PACKAGE + "/"))
    assert [p.name for p in export_dir.parent.iterdir()] == ["mae"]  # no temporary folder left
    assert manifest["standalone_decoder"]["does_not_check"]


@pytest.mark.slow
@pytest.mark.parametrize("modules", ["torchscript", "pt2"])
def test_standalone_scripts_write_pacps_bytes_and_pixels(export_dir, codec, sample_image, tmp_path, modules):
    """In a process that cannot import pacp: standalone_encode.py writes codec.compress's bytes (a 136x74 crop:
    padded), and standalone_decode.py decodes a 480x270 file to codec.decompress's pixels."""
    from PIL import Image

    from pacp_codec.image import save_image

    probe = _isolated(["-c", "import importlib.util as u, sys; print([u.find_spec(n) for n in "
                             "('pacp_codec', 'pacp_cli', 'pacp_training', 'pacp_eval', 'pacp_optimizer')]); print(sys.path)"],
                      tmp_path)
    assert probe.returncode == 0 and probe.stdout.startswith("[None, None, None, None, None]"), probe.stdout + probe.stderr
    assert str(REPO) + "'" not in probe.stdout and "'" + str(REPO / "cli") not in probe.stdout

    crop = np.ascontiguousarray(sample_image[:74, :136])
    Image.fromarray(crop).save(tmp_path / "crop.png")
    lmbda = 0.004
    result = _isolated([str(export_dir / "standalone_encode.py"), "crop.png", "crop.pacp", "--lmbda", str(lmbda),
                        "--modules", modules], tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "crop.pacp").read_bytes() == codec.compress(crop, lmbda)

    data = codec.compress(sample_image, 0.05)
    (tmp_path / "full.pacp").write_bytes(data)
    result = _isolated([str(export_dir / "standalone_decode.py"), "full.pacp", "full.png", "--modules", modules], tmp_path)
    assert result.returncode == 0, result.stderr
    assert np.array_equal(np.asarray(Image.open(tmp_path / "full.png")), codec.decompress(data))
    save_image(codec.decompress(data), tmp_path / "pacp.png")  # and the same file as pacp decode writes
    assert (tmp_path / "full.png").read_bytes() == (tmp_path / "pacp.png").read_bytes()

    # a version-2 (factorized) file of the same weights decodes too, to pacp's pixels
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec

    v2 = Codec(load_model(DEFAULT_CHECKPOINT)[0], precision="fp32").compress(crop, lmbda)
    (tmp_path / "v2.pacp").write_bytes(v2)
    result = _isolated([str(export_dir / "standalone_decode.py"), "v2.pacp", "v2.png", "--modules", modules], tmp_path)
    assert result.returncode == 0 and v2[4] == bitstream.FACTORIZED_VERSION, result.stderr
    assert np.array_equal(np.asarray(Image.open(tmp_path / "v2.png")), codec.decompress(v2))


@pytest.mark.slow
def test_standalone_decoder_refuses_damaged_and_foreign_files(export_dir, codec, sample_image, other_model_file,
                                                              tmp_path, capsys):
    """Another model's file, a crafted payload behind a valid CRC, and a truncated file: one line, status 2,
    no image. The crafted payload is run in an isolated process (CompressAI's decoder on hostile bytes)."""
    from pacp_codec.codec import Codec

    data = codec.compress(sample_image[:48, :64], 0.01)

    header, streams = bitstream.unpack(data, bitstream.STRIDE)
    rng = np.random.default_rng(3)
    crafted = bitstream.pack(header, [rng.integers(0, 256, len(s), dtype=np.uint8).tobytes() for s in streams])
    (tmp_path / "crafted.pacp").write_bytes(crafted)
    result = _isolated([str(export_dir / "standalone_decode.py"), "crafted.pacp", "out.png"], tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert "corrupt payload" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "out.png").exists()

    decode, encode = load_scripts(export_dir)
    other = Codec.from_checkpoint(other_model_file, precision="fp32").compress(sample_image[:32, :32], 0.01)
    cases = {"other.pacp": (other, "made by model"), "truncated.pacp": (data[:-9], "truncated file"),
             "crc.pacp": (data[:40] + bytes([data[40] ^ 1]) + data[41:], "checksum mismatch"),
             "streams.pacp": (recrc(data[:29] + struct.pack(">I", len(streams[0]) + 1) + data[33:]), "stream lengths add up"),
             "lambda.pacp": (recrc(data[:14] + struct.pack(">f", 5.0) + data[18:]), "outside the model's range")}
    for name, (content, message) in cases.items():
        (tmp_path / name).write_bytes(content)
        status = decode.run_main("standalone_decode.py", decode.main, [str(tmp_path / name), str(tmp_path / "out.png")])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and message in err, (name, err)
    assert not (tmp_path / "out.png").exists()

    # and the encoder: λ outside the range is clamped, as pacp encode does; a missing image is one line
    from PIL import Image

    Image.fromarray(sample_image[:32, :48]).save(tmp_path / "small.png")
    with pytest.warns(UserWarning, match="outside the model's trained range"):
        assert encode.main([str(tmp_path / "small.png"), str(tmp_path / "small.pacp"), "--lmbda", "9"]) == 0
    with pytest.warns(UserWarning):
        expected = codec.compress(sample_image[:32, :48], 9.0)
    assert (tmp_path / "small.pacp").read_bytes() == expected
    status = encode.run_main("standalone_encode.py", encode.main,
                             [str(tmp_path / "missing.png"), str(tmp_path / "x.pacp"), "--lmbda", "0.01"])
    assert status == 2 and "no such image file" in capsys.readouterr().err


@pytest.mark.slow
def test_export_force_replaces_an_export(export_dir, tmp_path, capsys):
    """--force replaces an export (and nothing else); without it the command refuses."""
    import shutil

    from pacp_cli.main import main

    copy = tmp_path / "mae"
    shutil.copytree(export_dir, copy)
    (copy / "stale.txt").write_text("x")
    assert main(["export", "--out", str(copy)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["export", "--out", str(copy), "--force"]) == 0
    assert not (copy / "stale.txt").exists() and (copy / "MANIFEST.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["mae"]


def test_scripts_and_their_modules_import_only_torch_numpy_pillow_compressai_and_each_other():
    import ast

    from test_layering import imported_names

    allowed = {"torch", "numpy", "numba", "PIL", "compressai", "standalone_decode", MODULES_PACKAGE} | set(sys.stdlib_module_names)
    for script in SCRIPTS:
        assert imported_names(TEMPLATES / script) - allowed == set(), script
    copied = {name.removesuffix(".py") for name in STANDALONE_MODULES}
    for name in STANDALONE_MODULES:
        path = REPO / "pacp_codec" / name
        assert imported_names(path) - allowed == set(), name
        relative = {node.module or node.names[0].name for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
                    if isinstance(node, ast.ImportFrom) and node.level}
        assert relative <= copied, (name, relative - copied)
