"""The causal-context entropy coder: same symbols in fewer bytes, bit-exact decoding, format v3, hostile streams."""

from __future__ import annotations

import dataclasses
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from pacp_codec import bitstream
from pacp_codec.checkpoint import load_model, model_id
from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
from pacp_codec.context import context_path
from pacp_codec.context_file import load_tables, save_tables
from pacp_codec.errors import BitstreamError, CheckpointError
from pacp_codec.image import load_image, pad_to_multiple, to_tensor
from pacp_codec.runtime import torch_threads

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "samples"
DATA = REPO / "tests" / "data"
LMBDAS = (0.0006, 0.004, 0.03, 0.3)
#: What the isolated decoder says of a payload coded with other tables: out-of-range symbols, or symbols whose
#: re-encoding is not the payload (which one depends on where the first wrong symbol falls).
REFUSED = "returned symbols that do not fit|does not decode to a valid latent"


@pytest.fixture(scope="module")
def factorized() -> Codec:
    """The shipped model's weights without context tables: the version-2 coder."""
    model, provenance = load_model(DEFAULT_CHECKPOINT)
    return Codec(model, provenance)


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return load_image(SAMPLES / "dashcam_060.png")[:128, :192].copy()


def _symbols(codec: Codec, image: np.ndarray, lmbda: float) -> np.ndarray:
    x, _ = pad_to_multiple(to_tensor(image), bitstream.STRIDE)
    y, gain = codec.model.analysis(x.contiguous(memory_format=torch.channels_last), bitstream.float32(lmbda))
    return codec.model.entropy_bottleneck.symbols(y[0], gain[0])


def _decoded_symbols(codec: Codec, data: bytes) -> np.ndarray:
    header, streams = bitstream.unpack(data, bitstream.STRIDE)
    return codec.model.context_coder.decompress_then(streams, header.latent_size(bitstream.STRIDE), header.lmbda,
                                                     lambda s: s.copy())


def test_the_shipped_model_has_context_tables_fitted_to_it(codec):
    assert codec.context is not None and context_path(DEFAULT_CHECKPOINT).is_file()
    assert codec.context.model_id == codec.weights_id and codec.model_id == codec.context.coding_id
    assert codec.context.info["settings"]["bands"] == codec.context.bands


@pytest.mark.parametrize("lmbda", LMBDAS)
def test_same_symbols_same_pixels_fewer_bytes(codec, factorized, image, lmbda):
    v3, v2 = codec.compress(image, lmbda), factorized.compress(image, lmbda)
    assert codec.read_header(v3).version == 3 and factorized.read_header(v2).version == 2
    assert len(v3) < len(v2)
    assert np.array_equal(_decoded_symbols(codec, v3), _symbols(codec, image, lmbda))
    pixels = codec.decompress(v3)
    assert np.array_equal(pixels, factorized.decompress(v2))
    assert np.array_equal(pixels, codec.decompress(v2))  # version 2 still decodes with the context model loaded


def test_a_version_2_file_of_the_previous_release_decodes_to_its_pixels_or_is_refused(codec):
    """Written by the factorized coder before version 3 existed, on an AMD EPYC (its fp32 decode there beside it).

    Version 2's CDFs are built from the float32 prior, whose last bits differ between CPUs (on an Intel Xeon
    8 channels' tables differ from the EPYC's): where they differ the file is refused, never decoded to other
    pixels (docs/codec.md)."""
    data = (DATA / "dashcam_64x64_v2.pacp").read_bytes()
    assert codec.read_header(data).version == 2
    expected = load_image(DATA / "dashcam_64x64_v2_decoded.png")
    fp32 = Codec.from_checkpoint(precision="fp32")
    try:
        pixels = fp32.decompress(data)
    except BitstreamError as error:
        assert re.search(REFUSED, str(error))
    else:
        assert np.array_equal(pixels, expected)


def _off_by_one(tables: tuple[list, list, list]) -> tuple[list, list, list]:
    """``tables`` with each channel's CDF entry nearest half the mass one count higher: what another CPU's
    rounding of the float32 prior gives (one count moved between two bins)."""
    cdfs, lengths, offsets = tables
    moved = []
    for cdf, length in zip(cdfs, lengths):
        cdf = list(cdf)
        k = min(range(1, length - 1), key=lambda i: abs(cdf[i] - (cdf[length - 1] >> 1)))
        cdf[k] += cdf[k] + 1 < cdf[k + 1]
        moved.append(cdf)
    return moved, lengths, offsets


def test_a_version_2_file_coded_with_other_tables_is_refused_not_decoded_to_other_pixels(factorized, image):
    bottleneck = factorized.model.entropy_bottleneck
    build = bottleneck._build_tables
    try:
        bottleneck._build_tables, bottleneck._tables_cache = (lambda s: _off_by_one(build(s))), None
        data = factorized.compress(image, 0.02)
    finally:
        del bottleneck._build_tables
        bottleneck._tables_cache = None
    assert data != factorized.compress(image, 0.02)  # the tables differ where the symbols are
    with pytest.raises(BitstreamError, match=REFUSED):
        factorized.decompress(data)


def test_a_version_3_file_needs_the_tables_it_was_coded_with(codec, factorized, image):
    data = codec.compress(image, 0.01)
    with pytest.raises(BitstreamError, match="has no context tables"):
        factorized.decompress(data)


def test_what_the_decoder_reads_does_not_depend_on_the_float_path(codec, image):
    """bf16 or fp32 transforms, 1 or 2 threads: the entropy decoder reads the same symbols from a file,
    and the file it writes from the same symbols is the same."""
    data = codec.compress(image, 0.01)
    reads = []
    for precision in ("fp32", "bf16"):
        other = Codec.from_checkpoint(precision=precision)
        for threads in (1, 2):
            with torch_threads(threads):
                reads.append(_decoded_symbols(other, data))
                assert other.decompress(data).shape == image.shape
    assert all(np.array_equal(reads[0], r) for r in reads[1:])
    header, _ = bitstream.unpack(data, bitstream.STRIDE)
    streams = codec.model.context_coder.compress(reads[0], header.lmbda)
    assert bitstream.pack(header, streams) == data


def test_a_file_written_with_bf16_transforms_decodes_in_fp32(image):
    bf16, fp32 = Codec.from_checkpoint(precision="bf16"), Codec.from_checkpoint(precision="fp32")
    data = bf16.compress(image, 0.02)
    assert np.array_equal(_decoded_symbols(fp32, data), _symbols(bf16, image, 0.02))
    assert np.abs(fp32.decompress(data).astype(int) - bf16.decompress(data).astype(int)).max() <= 8


def test_one_and_two_threads_give_the_same_bytes_and_pixels(codec, image):
    with torch_threads(1):
        one, pixels_one = codec.compress(image, 0.05), None
        pixels_one = codec.decompress(one)
    with torch_threads(2):
        two = codec.compress(image, 0.05)
        pixels_two = codec.decompress(one)
    assert one == two and np.array_equal(pixels_one, pixels_two)


def test_the_context_decoder_runs_without_torch(codec, image, tmp_path):
    """No float network chooses a CDF: the stream decodes in a process where PyTorch cannot be imported."""
    data = codec.compress(image, 0.01)
    header, streams = bitstream.unpack(data, bitstream.STRIDE)
    expected = _decoded_symbols(codec, data)
    script = f"""
import sys, numpy as np
sys.modules["torch"] = None  # any import of torch fails
from pacp_codec import bitstream
from pacp_codec.context import ContextStreamCoder, row_blocks
from pacp_codec.context_file import load_tables
tables = load_tables({str(context_path(DEFAULT_CHECKPOINT))!r})
header, streams = bitstream.unpack(open(sys.argv[1], "rb").read(), bitstream.STRIDE)
h, w = header.latent_size(bitstream.STRIDE)
coder = ContextStreamCoder(tables)
symbols = np.zeros((tables.channels, h, w), dtype=np.int32)
for (a, b), string in zip(row_blocks(h), streams):
    key = (tables.band(header.lmbda), b - a, w)
    block = np.zeros((tables.channels, b - a, w), dtype=np.int32)
    coder.plan(key).place(np.array(coder.decode_with_indexes(string, key), dtype=np.int32), block)
    symbols[:, a:b] = block
sys.stdout.buffer.write(symbols.tobytes())
"""
    path = tmp_path / "ctx_no_torch.pacp"
    path.write_bytes(data)
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, check=True).stdout
    assert np.array_equal(np.frombuffer(out, dtype=np.int32).reshape(expected.shape), expected)


def test_the_band_is_chosen_by_the_bits_of_the_float32_lambda(codec):
    tables = codec.context
    edges = [struct.unpack(">f", struct.pack(">I", int(e)))[0] for e in tables.band_edges]
    lo, hi = codec.lmbda_range
    assert tables.band(bitstream.float32(lo)) == 0 and tables.band(bitstream.float32(hi)) == tables.bands - 1
    for k, edge in enumerate(edges):
        below = np.nextafter(np.float32(edge), np.float32(0), dtype=np.float32)
        assert tables.band(float(below)) == k and tables.band(edge) == k + 1


def _with_crc(data: bytes) -> bytes:
    return data[:-4] + struct.pack(">I", zlib.crc32(data[:-4]))


def test_damaged_context_streams_are_refused(codec, image):
    data = codec.compress(image, 0.02)
    header, streams = bitstream.unpack(data, bitstream.STRIDE)
    start = bitstream.HEADER_SIZE + 4 * len(streams)
    rng = np.random.default_rng(0)
    for at in list(rng.integers(start, len(data) - 4, 6)) + [start, len(data) - 5]:
        damaged = bytearray(data)
        damaged[at] ^= 0xFF
        with pytest.raises(BitstreamError):
            codec.decompress(_with_crc(bytes(damaged)))
    one = bitstream.pack(header, [streams[0] + streams[1]])
    with pytest.raises(BitstreamError, match="coded in 2 streams"):
        codec.decompress(one)
    # the two streams are the latent's row halves (of equal height here): swapped, they are a valid file of the
    # latent with its halves swapped, and decode as that
    symbols = _decoded_symbols(codec, data)
    half = symbols.shape[1] // 2
    assert np.array_equal(_decoded_symbols(codec, bitstream.pack(header, streams[::-1])),
                          np.concatenate([symbols[:, half:], symbols[:, :half]], axis=1))
    junk = bitstream.pack(header, [bytes(rng.integers(0, 256, 64, dtype=np.uint8)), b"\xff" * 9])
    with pytest.raises(BitstreamError):
        codec.decompress(junk)
    assert np.array_equal(codec.decompress(data), codec.decompress(data))  # the decoder still works after all that


def test_tables_of_another_model_or_damaged_tables_are_refused(codec, tmp_path, other_model_file):
    model, _ = load_model(other_model_file)
    with pytest.raises(CheckpointError, match="refit them with pacp context-fit"):
        Codec(model, context=codec.context)
    broken = tmp_path / "broken_context.safetensors"
    t = codec.context
    bad = dataclasses.replace(t, refs=np.full_like(t.refs, t.channels - 1))
    with pytest.raises(CheckpointError, match="invalid context tables"):
        bad.validate()
    # a channel may not take the other channel of its group (decoded in the same stage) as a reference
    refs = t.refs.copy()
    refs[0, t.order[0, 1], 0] = t.order[0, 0]
    with pytest.raises(CheckpointError, match="not a channel of an earlier group"):
        dataclasses.replace(t, refs=refs).validate()
    broken.write_bytes(b"not safetensors")
    with pytest.raises(CheckpointError, match="unreadable context tables|not a pacp context-table file"):
        load_tables(broken)


def test_context_fit_is_deterministic_at_any_thread_count_and_its_tables_code(tmp_path):
    from pacp_training.context_fit import fit_context_tables

    model, _ = load_model(DEFAULT_CHECKPOINT)
    model.eval()
    images = [to_tensor(load_image(SAMPLES / f"dashcam_{k:03d}.png")[:64, :96].copy()) for k in (0, 60, 120)]
    with torch_threads(1):
        a = fit_context_tables(model, model_id(model), images, bands=2, bins=4)
    with torch_threads(2):
        b = fit_context_tables(model, model_id(model), images, bands=2, bins=4)
    assert a.coding_id == b.coding_id  # the same tables at any thread count
    save_tables(a, tmp_path / "t.safetensors")
    loaded = load_tables(tmp_path / "t.safetensors")
    assert loaded.coding_id == a.coding_id and loaded.bands == 2
    codec = Codec(load_model(DEFAULT_CHECKPOINT)[0], context=loaded)
    image = load_image(SAMPLES / "dashcam_180.png")[:48, :80].copy()
    for lmbda in (0.001, 0.2):
        data = codec.compress(image, lmbda)
        assert np.array_equal(_decoded_symbols(codec, data), _symbols(codec, image, lmbda))


def test_a_coder_keeps_a_bounded_number_of_stream_plans():
    """Files of ever new latent sizes (hostile or not) must not grow a long-lived decoder's plans without bound."""
    from pacp_codec.context import KEPT_PLANS, ContextStreamCoder

    coder = ContextStreamCoder(load_tables(context_path(DEFAULT_CHECKPOINT)))
    first = coder.plan((0, 2, 2))
    assert coder.plan((0, 2, 2)) is first  # kept while used
    for h in range(3, 3 + 2 * KEPT_PLANS):
        coder.plan((0, h, 2))
    assert len(coder._plans) == KEPT_PLANS and (0, 2, 2) not in coder._plans
    assert len(coder.plan((0, 2, 2))) == len(first)  # rebuilt the same


def test_a_stream_that_decodes_to_a_symbol_beyond_the_range_is_refused(codec, image):
    """A crafted stream whose residual puts a symbol past ±MAX_SYMBOL (no encoder writes one) is refused in the
    decoder, not handed on as a wrapped int32."""
    from compressai import ans

    from pacp_codec.context import block_context, row_blocks
    from pacp_codec.isolated_coder import MAX_SYMBOL

    lmbda = 0.02
    data = codec.compress(image, lmbda)
    header, streams = bitstream.unpack(data, bitstream.STRIDE)
    coder = codec.model.context_coder
    symbols = _symbols(codec, image, lmbda)
    (start, end), key = row_blocks(symbols.shape[1])[0], coder.keys(lmbda, symbols.shape[-2:])[0]
    plan = coder._coder.plan(key)
    bins, residuals = block_context(plan.band, symbols[:, start:end])
    residuals, indexes = residuals.reshape(-1)[plan.perm], bins.reshape(-1)[plan.perm] + plan.stage_shift
    assert plan.encode_residuals(ans.BufferedRansEncoder(), residuals, indexes) == streams[0]  # the encoder's bytes
    residuals[0] += 2 * MAX_SYMBOL
    crafted = plan.encode_residuals(ans.BufferedRansEncoder(), residuals, indexes)
    with pytest.raises(BitstreamError, match="beyond"):
        coder._coder.decode_with_indexes(crafted, key)
    with pytest.raises(BitstreamError):
        codec.decompress(bitstream.pack(header, [crafted, streams[1]]))
