"""The λ-scaled entropy bottleneck (CompressAI's at unit gain, exact round trips, real bytes = estimate) and its isolated decoder process."""

from __future__ import annotations

import gc
import math
import os
import signal

import numpy as np
import pytest
import torch
from compressai.entropy_models import EntropyBottleneck

from pacp_codec import isolated_coder
from pacp_codec.entropy import ScaledEntropyBottleneck
from pacp_codec.isolated_coder import IsolatedEntropyCoder
from pacp_codec.errors import BitstreamError
from pacp_codec.image import pad_to_multiple, to_tensor
from pacp_codec.models import STRIDE


@pytest.fixture()
def bottlenecks():
    torch.manual_seed(0)
    plain, scaled = EntropyBottleneck(8), ScaledEntropyBottleneck(8)
    with torch.no_grad():  # a density less trivial than the initial one
        for p in plain.parameters():
            p.add_(0.3 * torch.randn_like(p))
    scaled.load_state_dict(plain.state_dict())
    plain.update(force=True)
    return plain.eval(), scaled.eval()


def test_unit_gain_is_compressai_entropy_bottleneck(bottlenecks):
    plain, scaled = bottlenecks
    y = 4 * torch.randn(2, 8, 5, 7)
    ones = torch.ones(2, 8, 1, 1)
    y_plain, lk_plain = plain(y)
    y_scaled, lk_scaled = scaled(y, ones)
    torch.testing.assert_close(y_scaled, y_plain)
    torch.testing.assert_close(lk_scaled, lk_plain)
    one_stream = ScaledEntropyBottleneck(8, streams=1)
    one_stream.load_state_dict(scaled.state_dict())
    assert [streams for (streams,) in one_stream.compress(y, ones)] == plain.compress(y)


def test_rate_grad_scales_the_rates_gradient_into_the_latent_per_channel_and_nothing_else(bottlenecks):
    _, scaled = bottlenecks
    scaled.train()
    weights = torch.tensor([0.0, 1, 1, 0.5, 1, 1, 1, 1])

    def run(rate_grad):
        torch.manual_seed(1)  # the same noise
        y = (4 * torch.randn(2, 8, 5, 7)).requires_grad_()
        scale = torch.full((2, 8, 1, 1), 1.5, requires_grad=True)
        scaled.zero_grad()
        y_tilde, likelihoods = scaled(y, scale, rate_grad=rate_grad)
        (-torch.log2(likelihoods).sum() + y_tilde.sum()).backward()
        density = [p.grad.clone() for name, p in scaled.named_parameters() if name != "quantiles"]
        return y_tilde, likelihoods, y.grad, scale.grad, torch.cat([g.flatten() for g in density])

    full, ramped = run(None), run(weights)
    for a, b in zip(full[:2], ramped[:2]):
        torch.testing.assert_close(a, b)  # values unchanged
    torch.testing.assert_close(ramped[4], full[4])  # the densities learn as before
    through_y_tilde = torch.ones(2, 8, 5, 7)  # the gradient of y_tilde.sum(), not scaled
    torch.testing.assert_close(ramped[2] - through_y_tilde,
                               weights.view(1, -1, 1, 1) * (full[2] - through_y_tilde))
    torch.testing.assert_close(ramped[3], weights.view(1, -1, 1, 1) * full[3])


def test_streams_split_the_channels_and_decode_to_the_same_latent(bottlenecks):
    _, scaled = bottlenecks
    one_stream = ScaledEntropyBottleneck(8, streams=1)
    one_stream.load_state_dict(scaled.state_dict())
    y, gains = 4 * torch.randn(2, 8, 3, 5), torch.exp(torch.randn(2, 8, 1, 1))
    strings = scaled.compress(y, gains)
    assert [len(streams) for streams in strings] == [2, 2]
    assert scaled.stream_channels((3, 5)) == [range(0, 4), range(4, 8)]
    torch.testing.assert_close(scaled.decompress(strings, (3, 5), gains), one_stream.decompress(
        one_stream.compress(y, gains), (3, 5), gains))
    assert len(scaled.entropy_coder._workers) == 2  # one decoder process per stream
    with pytest.raises(BitstreamError, match="coded in 2 streams"):
        scaled.decompress([strings[0][:1]], (3, 5), gains[:1])


@pytest.mark.parametrize(
    "channels, size, groups",
    [(8, (1, 1), [4, 4]), (3, (1, 1), [3]), (2, (1, 1), [2]), (1, (1, 1), [1]), (1, (4, 4), [1]), (5, (1, 1), [2, 3])],
)
def test_no_stream_is_left_with_a_single_symbol(channels, size, groups):
    """CompressAI's encoder aborts on a one-symbol stream, so streams are merged rather than made that small."""
    assert [len(g) for g in ScaledEntropyBottleneck(channels).stream_channels(size)] == groups


def test_a_one_symbol_stream_is_refused_not_a_crash():
    bottleneck = ScaledEntropyBottleneck(1).eval()
    with pytest.raises(ValueError, match="at least 2 symbols"):
        bottleneck.compress(torch.zeros(1, 1, 1, 1), torch.ones(1, 1, 1, 1))


def test_round_trip_at_any_gain_returns_the_rounded_latent(bottlenecks):
    _, scaled = bottlenecks
    y = 4 * torch.randn(3, 8, 4, 6)
    gains = torch.exp(torch.randn(3, 8, 1, 1))
    strings = scaled.compress(y, gains)
    y_hat = scaled.decompress(strings, (4, 6), gains)
    for i in range(3):
        offsets = scaled.quantiles[:, 0, 1].detach() * scaled.coding_scale(gains[i])
        expected = torch.round(y[i] - offsets.view(-1, 1, 1)) + offsets.view(-1, 1, 1)
        torch.testing.assert_close(y_hat[i], expected)
        assert (y_hat[i] - y[i]).abs().max() <= 0.5 + 1e-5


def test_larger_gain_costs_more_bits_for_the_same_signal(bottlenecks):
    _, scaled = bottlenecks
    z = 4 * torch.randn(1, 8, 16, 16)
    sizes = [sum(map(len, scaled.compress(z * g, torch.full((1, 8, 1, 1), g))[0])) for g in (0.25, 1.0, 4.0)]
    assert sizes[0] < sizes[1] < sizes[2]


def test_real_bytes_match_the_models_estimate(codec, sample_image):
    """bpp from the factorized range-coded payload is within 3 % (+ a few bytes) of -log2 P(ŷ) of the model."""
    x, _ = pad_to_multiple(to_tensor(sample_image), STRIDE)
    lo, hi = codec.lmbda_range
    for lmbda in (lo, math.sqrt(lo * hi), hi):
        with torch.no_grad():
            estimate = float(-torch.log2(codec.model(x, lmbda)["likelihoods"]["y"]).sum()) / 8
        real = sum(map(len, codec.model.compress(x, lmbda, context=False)["strings"][0][0]))
        assert abs(real - estimate) <= 0.03 * estimate + 8, (lmbda, real, estimate)


class ByteCoder:
    """A stand-in range coder: each byte is a symbol; b"crash", b"hang", b"huge" and b"short" misbehave."""

    name = "bytes"

    def decode_with_indexes(self, string, indexes, cdfs, cdf_lengths, offsets):
        if string == b"crash":
            os.kill(os.getpid(), signal.SIGSEGV)
        if string == b"hang":
            while True:
                pass
        if string == b"huge":  # symbols beyond the range the encoder allows
            return [isolated_coder.MAX_SYMBOL + 1] * len(string)
        if string == b"short":  # fewer symbols than the latent has
            return [0]
        return [b for b in string.rstrip(b"!")] + [0] * (len(string) - len(string.rstrip(b"!")))

    def encode_with_indexes(self, symbols, indexes, cdfs, cdf_lengths, offsets):
        return bytes(symbols)


@pytest.mark.slow
def test_decoder_process_is_reused_for_good_payloads_and_replaced_after_a_bad_one(monkeypatch):
    monkeypatch.setattr(isolated_coder, "DECODE_BASE_S", 1.0)
    coder = IsolatedEntropyCoder(ByteCoder())

    def decode(payload: bytes):
        return coder.decode_with_indexes(payload, [0] * len(payload), [], [], [])

    assert decode(b"abc").tolist() == [97, 98, 99]
    pid = coder._workers[0].pid
    assert decode(b"xyz").tolist() == [120, 121, 122] and coder._workers[0].pid == pid
    for payload, message in [
        (b"crash", "failed on it"),
        (b"hang", "did not finish"),
        (b"ab!", "does not decode to a valid latent"),  # decodes, but does not re-encode to itself
        (b"huge", "symbols that do not fit"),
        (b"short", "symbols that do not fit"),
    ]:
        with pytest.raises(BitstreamError, match=message):
            decode(payload)
        assert coder._workers == []
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # ended and reaped
        assert decode(b"ok").tolist() == [111, 107]
        pid = coder._workers[0].pid
    del coder
    gc.collect()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # the last child went with its coder


def test_result_of_overlapped_work_is_withheld_when_the_check_fails():
    coder = IsolatedEntropyCoder(ByteCoder())
    seen = []
    assert coder.decode_then([b"hi"], [[0, 0]], ([], [], []), lambda v: seen.append(v.tolist()) or "done") == "done"
    with pytest.raises(BitstreamError, match="valid latent"):
        coder.decode_then([b"hi!"], [[0, 0, 0]], ([], [], []), lambda v: seen.append(v.tolist()) or "done")
    assert seen == [[104, 105], [104, 105, 0]]  # it ran on the symbols, but its result was not returned


@pytest.mark.slow
def test_streams_decode_in_processes_of_their_own_and_one_bad_stream_ends_them_all(monkeypatch):
    monkeypatch.setattr(isolated_coder, "DECODE_BASE_S", 1.0)
    coder = IsolatedEntropyCoder(ByteCoder())
    tables = ([], [], [])
    assert coder.decode_then([b"ab", b"cde"], [[0] * 2, [0] * 3], tables, lambda v: v.tolist()) == [97, 98, 99, 100, 101]
    pids = [worker.pid for worker in coder._workers]
    assert len(set(pids)) == 2
    assert coder.decode_then([b"fg", b"h"], [[0] * 2, [0]], tables, lambda v: v.tolist()) == [102, 103, 104]
    assert [worker.pid for worker in coder._workers] == pids  # reused
    for streams, message in [([b"ok", b"crash"], "failed on it"), ([b"hang", b"ok"], "did not finish"),
                             ([b"ok", b"ab!"], "valid latent"), ([b"short", b"ok"], "do not fit")]:
        with pytest.raises(BitstreamError, match=message):
            coder.decode_then(streams, [[0] * len(s) for s in streams], tables, lambda v: v)
        assert coder._workers == []
        for pid in pids:
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)  # every child ended and reaped, the good stream's too
        assert coder.decode_then([b"x", b"yz"], [[0], [0, 0]], tables, lambda v: v.tolist()) == [120, 121, 122]
        pids = [worker.pid for worker in coder._workers]


@pytest.mark.slow
def test_a_forked_process_gets_its_own_decoder_and_leaves_the_parents_alone():
    coder = IsolatedEntropyCoder(ByteCoder())
    assert coder.decode_with_indexes(b"ab", [0, 0], [], [], []).tolist() == [97, 98]
    parent_child = coder._workers[0].pid
    pid = os.fork()
    if pid == 0:  # a forked copy decodes with a child of its own, then exits normally
        ok = coder.decode_with_indexes(b"cd", [0, 0], [], [], []).tolist() == [99, 100]
        ok = ok and coder._workers[0].pid != parent_child
        del coder
        gc.collect()
        os._exit(0 if ok else 1)
    assert os.waitpid(pid, 0)[1] == 0
    os.kill(parent_child, 0)  # still running
    assert coder.decode_with_indexes(b"ef", [0, 0], [], [], []).tolist() == [101, 102]
    assert coder._workers[0].pid == parent_child


def test_encoder_refuses_symbols_beyond_the_coders_range():
    coder = IsolatedEntropyCoder(ByteCoder())
    assert coder.encode_with_indexes(np.array([104, 105], dtype=np.int32), [0, 0], [], [], []) == b"hi"
    for bad in (isolated_coder.MAX_SYMBOL + 1, -isolated_coder.MAX_SYMBOL - 1, np.iinfo(np.int32).min):
        with pytest.raises(ValueError, match="not an image this model can code"):
            coder.encode_with_indexes(np.array([0, bad], dtype=np.int32), [0, 0], [], [], [])


def test_a_copied_or_unpickled_bottleneck_keeps_the_isolated_decoder():
    import copy
    import pickle

    eb = ScaledEntropyBottleneck(8)
    for clone in (copy.deepcopy(eb), pickle.loads(pickle.dumps(eb))):
        assert isinstance(clone.entropy_coder, IsolatedEntropyCoder)
        assert clone.entropy_coder.name == eb.entropy_coder.name
