"""Every kind of bad .pacp file gets a clear BitstreamError; a fuzz test finds no crash or hang."""

from __future__ import annotations

import struct
import zlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pacp_codec import bitstream
from pacp_codec.codec import Codec
from pacp_codec.errors import BitstreamError


@pytest.fixture(scope="module")
def small_file(codec, sample_image) -> bytes:
    return codec.compress(sample_image[:48, :64].copy(), 0.01)


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack(">I", zlib.crc32(body))


def test_valid_file_decodes(codec, small_file):
    assert codec.decompress(small_file).shape == (48, 64, 3)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: b"", "empty file"),
        (lambda d: b"\x89PNG\r\n\x1a\n" + d[8:], "not a pacp file"),
        (lambda d: d[:10], "truncated file"),
        (lambda d: d[: len(d) // 2], "truncated file"),
        (lambda d: d + b"\x00", "trailing data"),
        (lambda d: d[:40] + bytes([d[40] ^ 0x10]) + d[41:], "checksum mismatch"),
        (lambda d: _with_crc(d[:4] + b"\x07" + d[5:-4]), "unsupported format version 7"),
        (lambda d: _with_crc(d[:5] + b"\x01" + d[6:-4]), "unsupported flags"),
        (lambda d: _with_crc(d[:18] + struct.pack(">HH", 0, 64) + d[22:-4]), "out of bounds"),
        (lambda d: _with_crc(d[:18] + struct.pack(">HH", 60000, 60000) + d[22:-4]), "out of bounds"),
        (lambda d: _with_crc(d[:22] + b"\x05" + d[23:-4]), "padding"),
        (lambda d: _with_crc(d[:14] + struct.pack(">f", float("nan")) + d[18:-4]), "invalid λ"),
        (lambda d: _with_crc(d[:14] + struct.pack(">f", 5.0) + d[18:-4]), "outside the model's range"),
        (lambda d: _with_crc(d[:6] + b"\xff" * 8 + d[14:-4]), "made by model"),
        (lambda d: _with_crc(d[:24] + struct.pack(">I", 0) + b""), "empty payload"),
    ],
)
def test_bad_files_are_refused(codec, small_file, mutate, message):
    with pytest.raises(BitstreamError, match=message):
        codec.decompress(mutate(small_file))


def test_payload_length_is_checked_before_use(codec, small_file):
    huge = _with_crc(small_file[:24] + struct.pack(">I", 2**32 - 1) + small_file[28:-4])
    with pytest.raises(BitstreamError, match="truncated"):
        codec.decompress(huge)


def test_file_from_another_model_is_refused(codec, small_file, other_model_file):
    other = Codec.from_checkpoint(other_model_file)
    with pytest.raises(BitstreamError, match="made by model"):
        other.decompress(small_file)
    with pytest.raises(BitstreamError, match="made by model"):
        codec.decompress(other.compress(bytes_to_image(small_file, codec), 0.01))


def bytes_to_image(data, codec):
    return codec.decompress(data)


def test_garbage_payload_with_valid_checksum_is_refused(codec, small_file):
    """The header and CRC are valid but the payload is not one the encoder made."""
    header, payload = bitstream.unpack(small_file, 16)
    for garbage in (b"\x00", b"\xff" * 3, b"\xff" * 64, bytes(range(256)) * 4, payload[::-1]):
        with pytest.raises(BitstreamError, match="corrupt payload"):
            codec.decompress(bitstream.pack(header, garbage))


def test_payload_with_extra_bytes_is_refused_by_the_reencoding_check(codec, small_file):
    """The range decoder ignores bytes after the stream; only re-encoding the symbols notices them."""
    header, payload = bitstream.unpack(small_file, 16)
    with pytest.raises(BitstreamError, match="does not decode to a valid latent"):
        codec.decompress(bitstream.pack(header, payload + b"\x00\x00"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_damaged_files_never_crash(codec, small_file, data):
    """Random truncations, bit flips, splices and payload rewrites (with a fixed-up CRC)."""
    kind = data.draw(st.sampled_from(["truncate", "flip", "splice", "payload"]))
    raw = bytearray(small_file)
    if kind == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
    elif kind == "splice":
        i = data.draw(st.integers(0, len(raw)))
        raw[i:i] = data.draw(st.binary(min_size=1, max_size=64))
    else:
        header, _ = bitstream.unpack(small_file, 16)
        raw = bytearray(bitstream.pack(header, data.draw(st.binary(min_size=1, max_size=2048))))
    try:
        out = codec.decompress(bytes(raw))
    except BitstreamError:
        return
    assert bytes(raw) == small_file or out.shape == (48, 64, 3)
