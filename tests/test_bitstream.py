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
        (lambda d: _with_crc(d[:28] + b"\x00" + d[29:-4]), "invalid stream count 0"),
        (lambda d: _with_crc(d[:28] + b"\x11" + d[29:-4]), "invalid stream count 17"),
        (lambda d: _with_crc(d[:29] + struct.pack(">I", 0) + d[33:-4]), "stream lengths add up"),
        (lambda d: _with_crc(d[:24] + struct.pack(">IBII", 0, 2, 0, 0)), "empty stream"),
        (lambda d: _with_crc(d[:24] + struct.pack(">IBI", 3, 1, 3) + b"abc"), "coded in 2 streams"),
    ],
)
def test_bad_files_are_refused(codec, small_file, mutate, message):
    with pytest.raises(BitstreamError, match=message):
        codec.decompress(mutate(small_file))


def test_payload_length_is_checked_before_use(codec, small_file):
    huge = _with_crc(small_file[:24] + struct.pack(">I", 2**32 - 1) + small_file[28:-4])
    with pytest.raises(BitstreamError, match="truncated"):
        codec.decompress(huge)


def test_the_latent_is_coded_in_two_streams_that_add_up_to_the_payload(small_file):
    header, streams = bitstream.unpack(small_file, 16)
    assert len(streams) == 2 and all(streams)
    (length,) = struct.unpack_from(">I", small_file, 24)
    assert len(small_file) == bitstream.HEADER_SIZE + 4 * len(streams) + length + bitstream.CRC_SIZE
    assert bitstream.pack(header, streams) == small_file


def test_an_old_version_1_file_is_refused_by_name(codec, small_file):
    with pytest.raises(BitstreamError, match="unsupported format version 1 .*reads versions 2 and 3"):
        codec.decompress(_with_crc(small_file[:4] + b"\x01" + small_file[5:-4]))


def test_file_from_another_model_is_refused(codec, small_file, other_model_file):
    other = Codec.from_checkpoint(other_model_file)
    with pytest.raises(BitstreamError, match="made by model"):
        other.decompress(small_file)
    with pytest.raises(BitstreamError, match="made by model"):
        codec.decompress(other.compress(bytes_to_image(small_file, codec), 0.01))


def bytes_to_image(data, codec):
    return codec.decompress(data)


@pytest.mark.slow
def test_garbage_payload_with_valid_checksum_is_refused(codec, small_file):
    """The header and CRC are valid but the payload is not one the encoder made."""
    header, (first, second) = bitstream.unpack(small_file, 16)
    for garbage in (b"\x00", b"\xff" * 3, b"\xff" * 64, bytes(range(256)) * 4, first[::-1], second):
        for streams in ([garbage, second], [first, garbage]):
            if streams != [first, second]:
                with pytest.raises(BitstreamError, match="corrupt payload"):
                    codec.decompress(bitstream.pack(header, streams))
    assert codec.decompress(small_file).shape == (48, 64, 3)  # fresh decoder processes after the failures


def test_payload_with_extra_bytes_is_refused_by_the_reencoding_check(codec, small_file):
    """The range decoder ignores bytes after the stream; only re-encoding the symbols notices them."""
    header, (first, second) = bitstream.unpack(small_file, 16)
    for streams in ([first + b"\x00\x00", second], [first, second + b"\x00"]):
        with pytest.raises(BitstreamError, match="does not decode to a valid latent"):
            codec.decompress(bitstream.pack(header, streams))


@pytest.mark.slow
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
        streams = data.draw(st.lists(st.binary(min_size=1, max_size=1024), min_size=1, max_size=3))
        raw = bytearray(bitstream.pack(header, streams))
    try:
        out = codec.decompress(bytes(raw))
    except BitstreamError:
        return
    assert bytes(raw) == small_file or out.shape == (48, 64, 3)
