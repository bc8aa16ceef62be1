"""``pacp export``: the codec as files that run without this package.

An export folder holds

* the analysis transform, the synthesis transform and the latent gain m3(λ) as
  TorchScript modules (``analysis.pt``, ``synthesis.pt``, ``latent_gain.pt``)
  and as ``torch.export`` programs (``*.pt2``), each with λ as an input tensor,
  so one file serves every rate and every image size that is a multiple of the
  stride;
* the entropy model as data (``entropy_model.npz``): the factorized density of
  each latent channel (CompressAI's ``EntropyBottleneck`` parameters and
  quantiles) from which the range coder's quantised CDFs, their lengths and
  offsets are built for the gain at the file's λ, the constants of that
  construction, and reference tables and gains at a few λ to check a
  re-implementation against;
* ``MANIFEST.json``: format, model id, λ range, stride, the bitstream format,
  the tensors' conventions, what each file is (with its SHA-256), and what the
  standalone decoder checks;
* ``standalone_decode.py`` and ``standalone_encode.py`` (copies of
  :mod:`pacp_codec.export_templates`), which import only torch, numpy,
  Pillow, numba, CompressAI's rANS coder and ``pacp_modules/``: the modules of this
  package that :data:`STANDALONE_MODULES` lists, copied at export time (the
  bitstream, the range coder's tables, the isolated range decoder, image
  reading and writing), so the scripts run pacp's own code, not a twin of it,
  and read and write the very files ``pacp encode``/``pacp decode`` do, byte
  for byte and pixel for pixel.

The exported modules are not the model's own (TorchScript cannot compile its
layers' forwards, which branch on autograd and call CompressAI's training
passes through ``super().forward``): they hold the model's parameters and call
the inference functions the model's own inference path calls
(:func:`~pacp_codec.layers.modulation_scales`,
:func:`~pacp_codec.layers.gdn_inference`,
:func:`~pacp_codec.layers.subpixel_conv`), in the same order on tensors of the
same layout (channels-last weights and activations, as
:class:`~pacp_codec.codec.Codec` runs), so that they compute what the codec
computes in float32 bit for bit. :func:`write_export` checks that before it
writes anything. The arithmetic is float32: bf16 (``--precision bf16``, what
``auto`` picks on CPUs with AMX or AVX512-BF16) is not exported.

The range coder is not scriptable (CompressAI's rANS is C++): the export
carries the tables' ingredients and the scripts call ``compressai.ans``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import List, Tuple

import numpy as np
import torch
from torch import Tensor, nn

from . import bitstream
from .checkpoint import MODEL_FORMAT, model_id
from .context import ContextTables, context_path
from .context_file import load_tables
from .errors import ConfigError, PacpError
from .fileio import recorded_path
from .layers import InPlaceGDN, ModulationNetwork, SubpixelConvTranspose2d, gdn_inference, modulation_scales, subpixel_conv
from .models import ModulatedAutoencoder
from .untrusted import read_json

#: The export folder's format (MANIFEST.json "format"); the standalone scripts read this one only.
EXPORT_FORMAT = "pacp-export/2"
HERE = Path(__file__).resolve().parent
TEMPLATES = HERE / "export_templates"
SCRIPTS = ("standalone_decode.py", "standalone_encode.py")
#: The modules of pacp_codec the standalone scripts import, copied into the export's package MODULES_PACKAGE
#: (their relative imports hold there). Each imports only the standard library, torch, numpy, Pillow, numba and the
#: others listed (tests/test_export.py checks it); a module a new bitstream format needs is added here.
STANDALONE_MODULES = ("errors.py", "fileio.py", "bitstream.py", "image.py", "entropy_tables.py", "isolated_coder.py",
                      "compressai_import.py", "untrusted.py", "context.py", "context_kernels.py")
#: the model's causal-context tables in an export of a model that has them (ContextTables.stored_arrays, and model_id)
CONTEXT_FILE = "context_tables.npz"
MODULES_PACKAGE = "pacp_modules"
#: λ at which reference gains and tables go into entropy_model.npz: this many, log-spaced over the range.
REFERENCE_LAMBDAS = 3


class ExportError(PacpError):
    """An export could not be made (or would not reproduce the model)."""


class Modulation(nn.Module):
    """:class:`~pacp_codec.layers.ModulationNetwork` for inference: λ (B,) -> one (B, C_k, 1, 1) scale per stage."""

    def __init__(self, net: ModulationNetwork) -> None:
        super().__init__()
        self.channels: List[int] = list(net.channels)
        self.fc1 = _copy(net.fc1)
        self.fc2 = _copy(net.fc2)
        self.out = _copy(net.out)
        self.register_buffer("log_lmbda_range", net.log_lmbda_range.detach().clone())

    def forward(self, lmbda: Tensor) -> List[Tensor]:
        lo = self.log_lmbda_range[0]
        hi = self.log_lmbda_range[1]
        t = (torch.log(lmbda.reshape(-1, 1).to(self.fc1.weight.dtype)) - lo) / (hi - lo)
        return modulation_scales(t, self.fc1.weight, self.fc1.bias, self.fc2.weight, self.fc2.bias, self.out.weight,
                                 self.out.bias, self.channels)


class GDN(nn.Module):
    """:class:`~pacp_codec.layers.InPlaceGDN`'s inference pass with its reparametrised β and γ as constants."""

    def __init__(self, gdn: InPlaceGDN) -> None:
        super().__init__()
        channels = gdn.beta.shape[0]
        with torch.no_grad():
            self.register_buffer("gamma", gdn.gamma_reparam(gdn.gamma).reshape(channels, channels, 1, 1).clone())
            self.register_buffer("beta", gdn.beta_reparam(gdn.beta).clone())
        self.inverse: bool = bool(gdn.inverse)

    def forward(self, x: Tensor) -> Tensor:
        return gdn_inference(x, self.gamma, self.beta, self.inverse)


def _copy(layer: nn.Module) -> nn.Module:
    """A detached copy of a layer (its own parameters, same values and layout)."""
    import copy

    clone = copy.deepcopy(layer)
    clone.requires_grad_(False)
    return clone


def _lmbda_vector(lmbda: Tensor, batch: int) -> Tensor:
    lmbda = lmbda.to(torch.float32).reshape(-1)
    if lmbda.numel() == 1:
        lmbda = lmbda.expand(batch)
    return lmbda


class AnalysisStage(nn.Module):
    """``x -> GDN(conv(x)) · m``: one stage of the analysis transform."""

    def __init__(self, conv: nn.Conv2d, gdn: InPlaceGDN) -> None:
        super().__init__()
        self.conv = _copy(conv)
        self.gdn = GDN(gdn)

    def forward(self, x: Tensor, scale: Tensor) -> Tensor:
        return self.gdn(self.conv(x)) * scale


class SynthesisStage(nn.Module):
    """``y -> deconv(IGDN(y) · d)``: one stage of the synthesis transform."""

    def __init__(self, igdn: InPlaceGDN, deconv: nn.ConvTranspose2d) -> None:
        super().__init__()
        self.igdn = GDN(igdn)
        self.deconv = _copy(deconv)

    def forward(self, y: Tensor, scale: Tensor) -> Tensor:
        return self.deconv(self.igdn(y) * scale)


class SubpixelConv(nn.Module):
    """:class:`~pacp_codec.layers.SubpixelConvTranspose2d`'s inference pass (a convolution, then a pixel shuffle)."""

    def __init__(self, layer: SubpixelConvTranspose2d) -> None:
        super().__init__()
        with torch.no_grad():
            self.register_buffer("weight", layer._subpixel_weight().clone())
            self.register_buffer("bias", layer.bias.repeat_interleave(layer.stride[0] ** 2).clone())
        self.stride: int = int(layer.stride[0])
        self.padding: int = int(layer.padding[0]) // int(layer.stride[0])

    def forward(self, x: Tensor) -> Tensor:
        return subpixel_conv(x, self.weight, self.bias, self.padding, self.stride)


class Analysis(nn.Module):
    """``forward(x, lmbda) -> (y, gain)``: the encoder transform f(x; θ, λ) and the latent gain m3(λ).

    ``x``: (B, 3, H, W) float32 RGB in [0, 1], H and W multiples of the stride;
    ``lmbda``: (1,) or (B,) float32. ``y``: (B, M, H/16, W/16) float32;
    ``gain``: (B, M, 1, 1). Computes :meth:`ModulatedAutoencoder.analysis` in float32.
    """

    def __init__(self, model: ModulatedAutoencoder) -> None:
        super().__init__()
        self.modulation = Modulation(model.modulation)
        self.stages = nn.ModuleList([AnalysisStage(c, g) for c, g in zip(model.g_a, model.gdn)])

    def forward(self, x: Tensor, lmbda: Tensor) -> Tuple[Tensor, Tensor]:
        scales = self.modulation(_lmbda_vector(lmbda, x.shape[0]))
        x = x.contiguous(memory_format=torch.channels_last)
        for i, stage in enumerate(self.stages):
            x = stage(x, scales[i])
        return x, scales[-1]


class Synthesis(nn.Module):
    """``forward(y_hat, lmbda) -> x_hat``: the decoder transform H(ŷ; ξ, λ), not clamped.

    ``y_hat``: (B, M, h, w) float32, the rounded latent (symbols plus offsets);
    ``x_hat``: (B, 3, 16h, 16w). Computes :meth:`ModulatedAutoencoder.synthesis`
    in float32 (its last layer in the sub-pixel form the codec decodes with).
    """

    def __init__(self, model: ModulatedAutoencoder) -> None:
        super().__init__()
        last = model.g_s[-1]
        if not isinstance(last, SubpixelConvTranspose2d):
            raise ExportError(f"the synthesis' last layer is a {type(last).__name__}, not the sub-pixel layer this export knows")
        self.demodulation = Modulation(model.demodulation)
        self.stages = nn.ModuleList([SynthesisStage(g, d) for g, d in zip(model.igdn[:-1], model.g_s[:-1])])
        self.last_igdn = GDN(model.igdn[-1])
        self.last = SubpixelConv(last)

    def forward(self, y_hat: Tensor, lmbda: Tensor) -> Tensor:
        scales = self.demodulation(_lmbda_vector(lmbda, y_hat.shape[0]))
        y = y_hat.contiguous(memory_format=torch.channels_last)
        for i, stage in enumerate(self.stages):
            y = stage(y, scales[i])
        return self.last(self.last_igdn(y) * scales[-1])


class LatentGain(nn.Module):
    """``forward(lmbda) -> gain``: m3(λ), shape (1, M, 1, 1), as :meth:`ModulatedAutoencoder.latent_gain`."""

    def __init__(self, model: ModulatedAutoencoder) -> None:
        super().__init__()
        self.modulation = Modulation(model.modulation)

    def forward(self, lmbda: Tensor) -> Tensor:
        return self.modulation(_lmbda_vector(lmbda, 1))[-1]


# ----------------------------------------------------------------------------------------------
# Writing an export


def build_modules(model: ModulatedAutoencoder) -> dict[str, nn.Module]:
    """The inference modules (eager, not yet scripted) of ``model``, with channels-last weights as the codec runs."""
    model = _inference_copy(model)
    return {"analysis": Analysis(model).eval(), "synthesis": Synthesis(model).eval(), "latent_gain": LatentGain(model).eval()}


def _inference_copy(model: ModulatedAutoencoder) -> ModulatedAutoencoder:
    """A copy of ``model`` as :class:`~pacp_codec.codec.Codec` runs it: eval, float32, channels-last weights."""
    clone = ModulatedAutoencoder(model.config)  # not copy.deepcopy: CompressAI's unpickling drops the isolated decoder
    clone.load_state_dict(model.state_dict())
    clone = clone.eval().to(memory_format=torch.channels_last)
    clone.set_precision("fp32")
    return clone


def _example_inputs(model: ModulatedAutoencoder) -> dict[str, tuple]:
    lmbda = torch.tensor([model.config.lmbda_min], dtype=torch.float32)
    return {
        "analysis": (torch.rand(1, 3, 2 * bitstream.STRIDE, 3 * bitstream.STRIDE), lmbda),
        "synthesis": (torch.rand(1, model.config.M, 2, 3), lmbda),
        "latent_gain": (lmbda,),
    }


def _programs(modules: dict[str, nn.Module], model: ModulatedAutoencoder) -> dict:
    """``torch.export`` programs of the modules: batch 1, any height and width (latent sides 1 to MAX_SIDE/STRIDE)."""
    from torch.export import Dim

    largest = bitstream.MAX_SIDE // bitstream.STRIDE
    rows, cols = Dim("rows", min=1, max=largest), Dim("cols", min=1, max=largest)
    shapes = {
        "analysis": ({2: bitstream.STRIDE * rows, 3: bitstream.STRIDE * cols}, None),
        "synthesis": ({2: rows, 3: cols}, None),
        "latent_gain": None,
    }
    examples = _example_inputs(model)
    with torch.no_grad():
        return {name: torch.export.export(module, examples[name], dynamic_shapes=shapes[name])
                for name, module in modules.items()}


def entropy_arrays(model: ModulatedAutoencoder, reference_lmbdas: list[float]) -> dict[str, np.ndarray]:
    """The contents of ``entropy_model.npz``: the density, its constants, the gain network, reference gains and tables."""
    eb = model.entropy_bottleneck
    arrays: dict[str, np.ndarray] = {
        "channels": np.array(eb.channels, dtype=np.int64),
        "precision": np.array(eb.entropy_coder_precision, dtype=np.int64),
        "scale_grid": np.array(eb.SCALE_GRID, dtype=np.int64),
        "streams": np.array(eb.streams, dtype=np.int64),
        "filters": np.array(len(eb.filters), dtype=np.int64),
        "quantiles": eb.quantiles.detach().cpu().contiguous().numpy(),
    }
    for i, matrix in enumerate(eb.matrices):
        arrays[f"matrix{i}"] = matrix.detach().cpu().contiguous().numpy()
    for i, bias in enumerate(eb.biases):
        arrays[f"bias{i}"] = bias.detach().cpu().contiguous().numpy()
    for i, factor in enumerate(eb.factors):
        arrays[f"factor{i}"] = factor.detach().cpu().contiguous().numpy()
    net = model.modulation
    rows = slice(sum(net.channels[:-1]), sum(net.channels))
    arrays.update({
        "gain_log_lmbda_range": net.log_lmbda_range.detach().cpu().numpy(),
        "gain_fc1_weight": net.fc1.weight.detach().cpu().numpy(), "gain_fc1_bias": net.fc1.bias.detach().cpu().numpy(),
        "gain_fc2_weight": net.fc2.weight.detach().cpu().numpy(), "gain_fc2_bias": net.fc2.bias.detach().cpu().numpy(),
        "gain_out_weight": net.out.weight[rows].detach().cpu().numpy(),
        "gain_out_bias": net.out.bias[rows].detach().cpu().numpy(),
    })
    gains, scales = [], []
    with torch.no_grad():
        for j, lmbda in enumerate(reference_lmbdas):
            gain = model.latent_gain(lmbda)
            s = eb.coding_scale(gain[-1])
            cdfs, lengths, offsets = eb.tables(gain[-1])
            gains.append(gain.reshape(-1).numpy())
            scales.append(s.numpy())
            arrays[f"reference{j}_cdf"] = np.asarray(cdfs, dtype=np.int32)
            arrays[f"reference{j}_cdf_length"] = np.asarray(lengths, dtype=np.int32)
            arrays[f"reference{j}_offset"] = np.asarray(offsets, dtype=np.int32)
    arrays["reference_lmbda"] = np.asarray(reference_lmbdas, dtype=np.float32)
    arrays["reference_gain"] = np.stack(gains).astype(np.float32)
    arrays["reference_scale"] = np.stack(scales).astype(np.float32)
    return {name: np.ascontiguousarray(a) if a.ndim else a for name, a in arrays.items()}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


FILES = {
    "analysis.pt": "TorchScript: forward(x, lmbda) -> (y, gain)",
    "synthesis.pt": "TorchScript: forward(y_hat, lmbda) -> x_hat",
    "latent_gain.pt": "TorchScript: forward(lmbda) -> gain",
    "analysis.pt2": "torch.export program (torch.export.load(...).module()): as analysis.pt, batch 1",
    "synthesis.pt2": "torch.export program: as synthesis.pt, batch 1",
    "latent_gain.pt2": "torch.export program: as latent_gain.pt",
    "entropy_model.npz": "the entropy model as data (numpy .npz, no pickles): see entropy_model",
    CONTEXT_FILE: "the causal-context tables (numpy .npz; pacp_codec/context.py), when the model has them",
    "standalone_decode.py": "python standalone_decode.py IN.pacp OUT.png [--modules torchscript|pt2]",
    "standalone_encode.py": "python standalone_encode.py IN.png OUT.pacp --lmbda L [--modules torchscript|pt2]",
    f"{MODULES_PACKAGE}/__init__.py": "the package of the pacp modules the scripts import",
    **{f"{MODULES_PACKAGE}/{name}": f"a copy of pacp_codec/{name}" for name in STANDALONE_MODULES},
}


def write_scripts(folder: Path) -> None:
    """The standalone scripts and the pacp modules they import (:data:`STANDALONE_MODULES`), copied into ``folder``."""
    package = folder / MODULES_PACKAGE
    package.mkdir(exist_ok=True)
    (package / "__init__.py").write_text('"""Copies of pacp_codec modules, made by pacp export for the standalone scripts."""\n',
                                         encoding="utf-8")
    for name in STANDALONE_MODULES:
        shutil.copyfile(HERE / name, package / name)
    for script in SCRIPTS:
        shutil.copyfile(TEMPLATES / script, folder / script)


def manifest(model: ModulatedAutoencoder, source: str | None, context: ContextTables | None = None) -> dict:
    """MANIFEST.json without its "files" entry (the SHA-256 of what is written)."""
    config = model.config
    weights_id = model_id(model).hex()
    return {
        "format": EXPORT_FORMAT,
        "model_id": context.coding_id.hex() if context else weights_id,
        "weights_id": weights_id,
        "context_tables": CONTEXT_FILE if context else None,
        "model_format": MODEL_FORMAT,
        "source": source,
        "architecture": {"name": "ModulatedAutoencoder", **config.to_dict()},
        "lmbda_range": [bitstream.float32(config.lmbda_min), bitstream.float32(config.lmbda_max)],
        "stride": bitstream.STRIDE,
        "bitstream": {"magic": bitstream.MAGIC.decode(),
                      "version": bitstream.VERSION if context else bitstream.FACTORIZED_VERSION,
                      "entropy_coding": "version 3: the causal-context tables of context_tables.npz, model_id naming "
                                        "the weights and the tables; version 2 (the factorized bottleneck, weights_id) "
                                        "is read too" if context else
                                        "version 2: the factorized bottleneck (the model has no context tables)",
                      "layout": f"{MODULES_PACKAGE}/bitstream.py (a copy of pacp_codec/bitstream.py)"},
        "arithmetic": "float32: bit for bit what pacp encode/decode compute with --precision fp32 (what auto picks on "
                      "CPUs without AMX or AVX512-BF16), on the same PyTorch build; bf16 is not exported (a file made "
                      "in bf16 decodes here, to the pixels pacp decode --precision fp32 gives)",
        "modules": _modules_entry(config.M),
        "entropy_model": ENTROPY_MODEL,
        "standalone_decoder": STANDALONE_DECODER,
        "torch_version": torch.__version__,
        "numpy_version": np.__version__,
        "compressai_version": _compressai_version(),
    }


def _modules_entry(M: int) -> dict:
    """MANIFEST.json "modules": each exported module's files, inputs and outputs (``M`` latent channels)."""
    lmbda = "(1,) or (B,) float32, the header's λ"
    return {
        "analysis": {"torchscript": "analysis.pt", "pt2": "analysis.pt2",
                     "inputs": {"x": "(B, 3, H, W) float32 RGB in [0, 1] (uint8 / 255), H and W multiples of the "
                                     "stride: the image padded at the bottom and right by edge replication",
                                "lmbda": lmbda},
                     "outputs": {"y": f"(B, {M}, H/16, W/16) float32 latent", "gain": f"(B, {M}, 1, 1) float32 m3(λ)"}},
        "synthesis": {"torchscript": "synthesis.pt", "pt2": "synthesis.pt2",
                      "inputs": {"y_hat": f"(B, {M}, h, w) float32: symbols + offsets", "lmbda": lmbda},
                      "outputs": {"x_hat": "(B, 3, 16h, 16w) float32, not clamped: pixels = round(clamp(x_hat, 0, 1) "
                                           "· 255) as uint8, cropped to the header's height and width"}},
        "latent_gain": {"torchscript": "latent_gain.pt", "pt2": "latent_gain.pt2", "inputs": {"lmbda": "(1,) float32"},
                        "outputs": {"gain": f"(1, {M}, 1, 1) float32 m3(λ), as the analysis returns it"}},
        "note": "the .pt2 programs take batch 1 and latent sides 1 to max_side/stride; the TorchScript modules any batch",
    }


#: MANIFEST.json "entropy_model": what entropy_model.npz holds and where the code that reads it is.
ENTROPY_MODEL = {
    "file": "entropy_model.npz",
    "coder": "CompressAI's rANS coder (compressai.ans, C++: not scriptable, so the export carries the tables' "
             "ingredients and the scripts call it), its decoder isolated (see standalone_decoder)",
    "tables": f"{MODULES_PACKAGE}/entropy_tables.py (a copy of pacp_codec/entropy_tables.py) builds the coding scale, "
              "the symbols' offsets, the CDF tables and the streams' channels from the arrays: quantiles (C, 1, 3), "
              "matrixI/biasI/factorI (the factorized density), precision, scale_grid, streams",
    "gain": "gain_* arrays: m3(λ) = exp(out(relu(fc2(relu(fc1(t)))))) with t = (ln λ - a) / (b - a), "
            "(a, b) = gain_log_lmbda_range; latent_gain.pt computes it bit for bit (another evaluation may differ in "
            "the last bits, which can move the coding scale by one grid step)",
    "reference": "reference_lmbda (K,), reference_gain and reference_scale (K, C), referenceJ_cdf / _cdf_length / "
                 "_offset: the codec's gains and tables at those λ, to check a re-implementation against",
}

#: MANIFEST.json "standalone_decoder": what standalone_decode.py checks, and what it does not.
STANDALONE_DECODER = {
    "checks": [
        "the export's entropy model and modules against their SHA-256 in this manifest",
        "the file as pacp decode checks it (pacp_modules/bitstream.py): header, length, CRC-32, sizes, padding, λ "
        "within lmbda_range, stream lengths, the model id, the stream count of the latent's size",
        "range decoding as pacp decode does it (pacp_modules/isolated_coder.py): each stream in a child process of "
        "its own, limited in CPU time and by a deadline; its symbols counted and range-checked before use, and "
        "re-encoded: a payload that is not exactly what the encoder writes for them is refused before the image is "
        "written",
    ],
    "does_not_check": [
        "the input file's size before it is read whole (as pacp decode)",
        "the memory of the range decoder's processes and of the synthesis transform for the size a file declares "
        "(up to max_side a side: several GB; as pacp decode)",
        "the export folder itself: the TorchScript and .pt2 files and pacp_modules/ are code, loaded as they are; "
        "their SHA-256 detects damage, not tampering (the manifest can be edited too)",
        "anything on systems other than POSIX ones (Linux, macOS): the isolated decoder forks",
        "the decoding processes' other effects: they run as the same user, with the same rights",
    ],
}


def _compressai_version() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("compressai")
    except PackageNotFoundError:
        return None


def load_scripts(folder: str | os.PathLike) -> tuple:
    """``standalone_decode.py`` and ``standalone_encode.py`` of ``folder`` (an export, or a folder
    :func:`write_scripts` wrote) as modules, in this process.

    ``sys.path`` and ``sys.modules`` are left as they were: the scripts' own names (``standalone_decode``,
    ``pacp_modules``) are removed after loading, so scripts of several folders load side by side.
    """
    import importlib.util
    import sys

    def own(name: str) -> bool:
        return name == "standalone_decode" or name.split(".")[0] == MODULES_PACKAGE

    def load(name: str, file: str):
        spec = importlib.util.spec_from_file_location(name, Path(folder) / file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    path, previous = list(sys.path), {k: v for k, v in sys.modules.items() if own(k)}
    for name in previous:
        del sys.modules[name]
    try:
        decoder = load("standalone_decode", "standalone_decode.py")
        sys.modules["standalone_decode"] = decoder
        encoder = load("standalone_encode", "standalone_encode.py")
    finally:
        sys.path[:] = path
        for name in [k for k in sys.modules if own(k)]:
            del sys.modules[name]
        sys.modules.update(previous)
    return decoder, encoder


def _test_images() -> list[np.ndarray]:
    """Two small images of other sizes than each other and than the export's examples (not multiples of the stride)."""
    rng = np.random.default_rng(0)
    smooth = np.linspace(0, 255, 40 * 27 * 3).reshape(27, 40, 3)
    return [np.clip(smooth + rng.normal(0, 12, smooth.shape), 0, 255).astype(np.uint8),
            rng.integers(0, 256, (45, 20, 3), dtype=np.uint8)]


def self_check(folder: Path, model: ModulatedAutoencoder, context: ContextTables | None = None) -> None:
    """Runs the written export's standalone code on two images at both ends of the λ range, with each kind of module;
    :class:`ExportError` unless it writes the codec's bytes and decodes the codec's pixels."""
    from .codec import Codec

    codec = Codec(_inference_copy(model), precision="fp32", context=context)
    standalone, standalone_encode = load_scripts(folder)
    lo, hi = (bitstream.float32(v) for v in model.lmbda_range)
    cases = list(zip(_test_images(), (lo, hi)))
    for kind in ("torchscript", "pt2"):
        encoder = standalone.Export(folder, ("analysis",), kind)
        decoder = standalone.Export(folder, ("latent_gain", "synthesis"), kind)
        for image, lmbda in cases:
            data = codec.compress(image, lmbda)
            try:
                mine = standalone_encode.encode(encoder, image, lmbda)
                pixels = standalone.decode(decoder, data)
            except standalone.PacpError as exc:
                raise ExportError(f"the export's {kind} scripts fail on a test image: {exc}") from None
            if mine != data:
                raise ExportError(f"the export's {kind} encoder does not write the codec's bytes (λ={lmbda:g}, "
                                  f"{image.shape[1]}x{image.shape[0]}): not written")
            if not np.array_equal(pixels, codec.decompress(data)):
                raise ExportError(f"the export's {kind} decoder does not give the codec's pixels (λ={lmbda:g}): not written")


def write_export(model: ModulatedAutoencoder, out: str | os.PathLike, source: str | None = None,
                 force: bool = False, context: ContextTables | None = None) -> dict:
    """Writes the export of ``model`` (with its causal-context tables ``context``, if any) to the folder ``out``,
    atomically; returns its manifest.

    Everything is written into a temporary folder beside ``out``, checked
    (:func:`self_check`) and only then renamed to ``out``: an error leaves
    nothing behind. ``out`` must not exist, or be an empty folder, or (with
    ``force``) hold an export, which is replaced.
    """
    out = Path(out)
    old_export = _check_target(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = _inference_copy(model)
    info = manifest(model, source, context)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        modules = build_modules(model)
        with warnings.catch_warnings():  # PyTorch 2.14 marks TorchScript deprecated; the export writes both kinds
            warnings.filterwarnings("ignore", message=r".*torch\.jit\..*deprecated", category=FutureWarning)
            for name, module in modules.items():
                torch.jit.save(torch.jit.script(module), str(tmp / f"{name}.pt"))
        with warnings.catch_warnings():
            # channels-last weights are not "complete" tensors to torch.export's packager, which then says so
            # (a concern for weights off the CPU only); their layout and values survive: self_check runs them
            warnings.filterwarnings("ignore", message="No complete tensor found in the group")
            for name, program in _programs(modules, model).items():
                torch.export.save(program, str(tmp / f"{name}.pt2"))
        lo, hi = (bitstream.float32(v) for v in model.lmbda_range)
        reference = [bitstream.float32(v) for v in np.geomspace(lo, hi, REFERENCE_LAMBDAS)]
        np.savez_compressed(tmp / "entropy_model.npz", **entropy_arrays(model, reference))
        if context is not None:
            np.savez_compressed(tmp / CONTEXT_FILE, **context.stored_arrays(),
                                model_id=np.frombuffer(context.model_id, dtype=np.uint8))
        write_scripts(tmp)
        info["files"] = {}
        for name, what in FILES.items():
            path = tmp / name
            if name == CONTEXT_FILE and context is None:
                continue
            _fsync(path)
            info["files"][name] = {"sha256": _sha256(path), "bytes": path.stat().st_size, "what": what}
        (tmp / "MANIFEST.json").write_text(json.dumps(info, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        _fsync(tmp / "MANIFEST.json")
        umask = os.umask(0)
        os.umask(umask)
        for script in SCRIPTS:
            os.chmod(tmp / script, 0o777 & ~umask)
        os.chmod(tmp, 0o777 & ~umask)
        self_check(tmp, model, context)
        shutil.rmtree(tmp / MODULES_PACKAGE / "__pycache__", ignore_errors=True)  # the check's compiled modules
        if old_export:
            aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.rename(out, aside / out.name)
            os.rename(tmp, out)
            shutil.rmtree(aside)
        else:
            os.rename(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return info


def _check_target(out: Path, force: bool) -> bool:
    """Whether ``out`` holds an export to replace; :class:`ConfigError` where it cannot be written."""
    if not out.exists():
        return False
    if not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if not any(out.iterdir()):
        return False
    try:
        manifest = read_json(out / "MANIFEST.json", "export manifest")
    except ConfigError:
        manifest = None
    if not isinstance(manifest, dict) or manifest.get("format") != EXPORT_FORMAT:
        raise ConfigError(f"--out {out}: exists and is not an empty folder or a pacp export: choose another folder")
    if not force:
        raise ConfigError(f"--out {out}: holds an export already (--force replaces it)")
    return True


def export_checkpoint(checkpoint: str | os.PathLike | None, out: str | os.PathLike, force: bool = False) -> dict:
    """Loads a model file or training checkpoint (None: the shipped model) and writes its export to ``out``."""
    from .checkpoint import load_model
    from .codec import DEFAULT_CHECKPOINT

    path = Path(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint)
    _check_target(Path(out), force)  # before the model is loaded: a quick error for a bad --out
    model, _ = load_model(path)
    tables = context_path(path)
    context = load_tables(tables) if tables.is_file() else None
    return write_export(model, out, source=recorded_path(path), force=force, context=context)
