"""Context tables in updates (format version 3): adapted on frames, carried exactly, checked field by field.

A tiny random base with tables fitted to two 64x64 crops (two λ bands, four bins); its "adapted" model moves a
few weights, its adapted tables are the base's with CDFs refitted to two 128x128 crops of other parts of the frames. Crafted files are the valid
update's content with one thing changed, framed and checksummed as an attacker would.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from pacp_codec.checkpoint import model_id, save_model
from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
from pacp_codec.context import context_path
from pacp_codec.context_file import load_tables, save_tables
from pacp_codec.errors import BitstreamError
from pacp_codec.image import load_image, to_tensor
from pacp_codec.models import MAEConfig, ModulatedAutoencoder
from pacp_codec.update import (UpdateError, adapted_names, adapted_tables, decode_update, encode_update, fresh_copy,
                               make_update, quantization_steps, read_update)
from pacp_training.context_adapt import adapt_tables, band_centres, cdf_counts
from pacp_training.context_fit import fit_context_tables
from test_update_file import REPO, content, frame

TINY = MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932)
FIT = [load_image(REPO / "samples" / f"dashcam_{i:03d}.png")[:64, :64].copy() for i in (0, 60)]
#: the camera's frames the tables adapt to: other, larger crops than those the base's tables were fitted to
FRAMES = [load_image(REPO / "samples" / f"dashcam_{i:03d}.png")[100:228, 300:428].copy() for i in (0, 60)]


@pytest.fixture(scope="module")
def setup():
    """(base, its tables, the adapted model, its tables, the update's bytes)."""
    torch.manual_seed(0)
    base = ModulatedAutoencoder(TINY).eval()
    steps = quantization_steps(base, adapted_names(base, ["all"]))
    adapted = fresh_copy(base)
    with torch.no_grad():
        dict(adapted.named_parameters())["g_a.0.weight"].view(-1)[:50] += 4 * steps["g_a.0.weight"]
    base_tables = fit_context_tables(base, model_id(base), [to_tensor(f) for f in FIT], bands=2, bins=4)
    tables = adapt_tables(base_tables, adapted, FRAMES, model_id(adapted), prior=4.0, min_saving=0.0)
    data = encode_update(make_update(base, adapted, ["all"], steps, {"relative": 0.1, "small": 5e-4},
                                     context=tables, base_context=base_tables))
    return base, base_tables, adapted, tables, data


def test_adapted_tables_keep_the_structure(setup):
    base, base_tables, adapted, tables, _ = setup
    a, b = tables.stored_arrays(), base_tables.stored_arrays()
    assert all(np.array_equal(a[k], b[k]) for k in a if k != "cdf") and not np.array_equal(a["cdf"], b["cdf"])
    assert tables.model_id == model_id(adapted) and tables.info["adaptation"]["refitted_cdfs"] > 0
    # a saving no CDF reaches keeps the base's CDFs; counts are of every coded symbol, per band
    kept = adapt_tables(base_tables, adapted, FRAMES, model_id(adapted), min_saving=1e9)
    assert np.array_equal(kept.cdf, base_tables.cdf)
    assert cdf_counts(base_tables, adapted, FRAMES).sum() == base_tables.bands * 2 * TINY.M * 8 * 8


def test_the_shipped_tables_adapted_to_dashcam_crops_code_them_in_fewer_bytes():
    """Real files of the shipped model (same symbols) at three band centres: the tables adapted to two
    256x256 dash-camera crops against the shipped ones (fitted to CID22)."""
    codec = Codec.from_checkpoint(precision="fp32")
    crops = [load_image(REPO / "samples" / f"dashcam_{i:03d}.png")[:256, 100:356].copy() for i in (0, 60)]
    tables = adapt_tables(codec.context, codec.model, crops, codec.weights_id, min_saving=0.0)
    adapted = Codec(fresh_copy(codec.model), precision="fp32", context=tables)
    centres = band_centres(tables, codec.lmbda_range)
    for lmbda in (centres[0], centres[7], centres[15]):
        for crop in crops:
            ours, theirs = adapted.compress(crop, lmbda), codec.compress(crop, lmbda)
            assert len(ours) < len(theirs), (lmbda, len(ours), len(theirs))
            assert np.array_equal(adapted.decompress(ours), codec.decompress(theirs))  # same symbols, same pixels


def test_the_update_carries_the_tables_exactly(setup):
    base, base_tables, adapted, tables, data = setup
    assert data[7] == 3
    update = decode_update(data, base, base_tables)
    assert update.context.coding_id == tables.coding_id and update.context.model_id == model_id(adapted)
    for name, value in tables.stored_arrays().items():
        got = update.context.stored_arrays()[name]
        assert got.dtype == value.dtype and got.tobytes() == value.tobytes(), name
    assert adapted_tables(update, base_tables) is update.context
    image = load_image(REPO / "samples" / "dashcam_000.png")[:48, :64].copy()
    coded = Codec(fresh_copy(adapted), precision="fp32", context=tables).compress(image, 0.01)
    applied = Codec(fresh_copy(adapted), precision="fp32", context=update.context)
    assert applied.compress(image, 0.01) == coded
    assert np.array_equal(applied.decompress(coded), Codec(fresh_copy(adapted), precision="fp32").decompress(
        Codec(fresh_copy(adapted), precision="fp32").compress(image, 0.01)))
    restamped = Codec(fresh_copy(adapted), precision="fp32", context=dataclasses.replace(base_tables, model_id=model_id(adapted)))
    with pytest.raises(BitstreamError):  # the other tables' coding id: refused, never decoded with them
        restamped.decompress(coded)


def test_tables_need_the_base_tables_they_were_coded_against(setup):
    base, base_tables, _, _, data = setup
    with pytest.raises(UpdateError, match="the base has no context tables"):
        decode_update(data, base)
    other = dataclasses.replace(base_tables, weights=base_tables.weights + 1)
    with pytest.raises(UpdateError, match="were coded against tables .* the base's are"):
        decode_update(data, base, other)


CONTEXT_CASES = {
    "context empty": (lambda c: c.clear(), "context is {}"),
    "adapted id not hex": (lambda c: c.update(adapted="x" * 16), "context.adapted is 'xxxx"),
    "base id of other tables": (lambda c: c.update(base="0" * 16), "coded against tables 0000000000000000"),
    "unknown array": (lambda c: c["arrays"].append({"name": "evil", "int": "int8"}), "context.arrays\\[1\\].name is 'evil'"),
    "array twice": (lambda c: c["arrays"].append(dict(c["arrays"][0])), "context.arrays\\[1\\].name .* each once"),
    "unknown integer type": (lambda c: c["arrays"][0].update(int="float64"), "context.arrays\\[0\\].int is 'float64'"),
    "adapted id of other tables": (lambda c: c.update(adapted="0" * 16), "coding id .* it names 0000000000000000"),
}


def _framed(data, header, blob):
    return frame(data[8:24], json.dumps(header).encode() + b"\n" + blob)


@pytest.mark.parametrize("case", CONTEXT_CASES)
def test_a_crafted_context_header_is_refused_by_name(setup, case):
    base, base_tables, _, _, data = setup
    edit, message = CONTEXT_CASES[case]
    header, blob = content(data)
    edit(header["context"])
    with pytest.raises(UpdateError, match=message) as info:
        decode_update(_framed(data, header, blob), base, base_tables)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400


def _with_cdf_differences(data, base_tables, change):
    """The update with its cdf differences replaced by ``change(differences)``, coded as int32."""
    header, blob = content(data)
    entry = header["context"]["arrays"][0]
    assert entry["name"] == "cdf"
    itemsize = np.dtype(entry["int"]).itemsize
    size = base_tables.cdf.size * itemsize
    delta = np.frombuffer(blob[-size:], np.dtype(entry["int"]).newbyteorder("<")).astype(np.int64)
    entry["int"] = "int64"
    return _framed(data, header, blob[:-size] + change(delta.copy()).astype("<i8").tobytes())


def _negative(d):
    d[:2] = [0, -70000]
    return d


def _non_monotone(tables, at):
    """A change that makes the third value of the CDF at ``at`` one below its second, every other value unchanged."""
    def change(d):
        gap = int(tables.cdf[at + 2]) - int(tables.cdf[at + 1])
        d[at + 2] -= gap + 1
        d[at + 3] += gap + 1
        return d
    return change


def _past_uint16(d):
    d[0] += 70000
    return d


def _huge(d):
    d[0] = 2**62 + 1
    return d


@pytest.mark.parametrize("change, message", [
    (lambda d: d, None),
    (_negative, "leaves the range of uint16"),
    (_past_uint16, "leaves the range of uint16"),
    (_huge, "changes by more than 2\\^62"),
    (lambda d: np.where(np.arange(d.size) == 5, 1 << 17 + 1, d), "changes by more than 2\\^17"),
    ("non-monotone", "invalid context tables \\(CDF at {} is not a 16-bit CDF\\)"),
], ids=["unchanged", "negative", "past uint16", "huge", "past 2^17", "non-monotone"])
def test_crafted_table_values_are_refused_by_the_tables_checks(setup, change, message):
    base, base_tables, _, tables, data = setup
    if change == "non-monotone":
        at = min(st for st, n in zip(tables.cdf_start.ravel(), tables.cdf_length.ravel()) if n >= 4)
        change, message = _non_monotone(tables, int(at)), message.format(at)
    crafted = _with_cdf_differences(data, base_tables, change)
    if message is None:  # the re-coding alone is valid
        assert decode_update(crafted, base, base_tables).context.coding_id == tables.coding_id
        return
    with pytest.raises(UpdateError, match=message) as info:
        decode_update(crafted, base, base_tables)
    assert "\n" not in str(info.value)


def test_truncated_or_longer_table_arrays_are_refused(setup):
    base, base_tables, _, _, data = setup
    header, blob = content(data)
    with pytest.raises(UpdateError, match="arrays end before the last context-table array"):
        decode_update(_framed(data, header, blob[:-1]), base, base_tables)
    with pytest.raises(UpdateError, match="2 bytes after its last coded array"):
        decode_update(_framed(data, header, blob + b"\0\0"), base, base_tables)


def test_pacp_apply_writes_the_model_and_its_tables_and_refuses_bad_tables(setup, tmp_path, capsys):
    from pacp_cli.main import main

    base, base_tables, adapted, tables, data = setup
    save_model(base, tmp_path / "base.safetensors")
    save_tables(base_tables, context_path(tmp_path / "base.safetensors"))
    (tmp_path / "u.pacpu").write_bytes(data)
    out = tmp_path / "cam.safetensors"
    args = ["apply", str(tmp_path / "u.pacpu"), "--out", str(out), "--checkpoint", str(tmp_path / "base.safetensors")]
    assert main(args) == 0
    written = load_tables(context_path(out))
    assert written.coding_id == tables.coding_id and Codec.from_checkpoint(out).model_id == tables.coding_id
    capsys.readouterr()
    (tmp_path / "bad.pacpu").write_bytes(_with_cdf_differences(data, base_tables, _past_uint16))
    out2 = tmp_path / "bad.safetensors"
    assert main(["apply", str(tmp_path / "bad.pacpu"), "--out", str(out2), "--checkpoint",
                 str(tmp_path / "base.safetensors")]) == 2
    err = capsys.readouterr().err
    assert "leaves the range of uint16" in err and err.count("\n") == 1
    assert not out2.exists() and not context_path(out2).exists()


def test_a_version_2_update_applies_with_the_base_tables_restamped(tmp_path, capsys):
    """The shipped RSU update (format version 2, no tables): the applied model gets the shipped tables stamped
    with its id (not the λ table, measured without them); a file coded with them decodes, the shipped model's
    own files are refused by the adapted model's id."""
    from pacp_cli.main import main

    shipped = REPO / "results" / "rsu_dashcam" / "all_600s" / "update.pacpu"
    assert read_update(shipped)[7] == 2
    out = tmp_path / "cam.safetensors"
    assert main(["apply", str(shipped), "--out", str(out)]) == 0
    assert "measured without context tables: not written" in capsys.readouterr().out
    base_tables = load_tables(context_path(DEFAULT_CHECKPOINT))
    written = load_tables(context_path(out))
    assert written.model_id.hex() == "8ae4fdb00804b755" and written.coding_id != base_tables.coding_id
    assert all(np.array_equal(a, b) for a, b in zip(written.stored_arrays().values(), base_tables.stored_arrays().values()))
    assert not (tmp_path / "cam_lut.json").exists()
    codec = Codec.from_checkpoint(out, "fp32")
    image = load_image(REPO / "samples" / "dashcam_000.png")[:64, :96].copy()
    assert codec.read_header(codec.compress(image, 0.01)).version == 3
    with pytest.raises(BitstreamError):
        codec.decompress(Codec.from_checkpoint(precision="fp32").compress(image, 0.01))
