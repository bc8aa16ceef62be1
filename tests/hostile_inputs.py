"""Hostile files for each reader pacp has (issue #43): how each is made from a valid file, read, and judged.

Shared by ``tests/test_fuzz_readers.py`` (a fixed small budget of cases; the ``slow`` marker runs more) and
``scripts/fuzz_readers.py`` (a bigger batch and its figures). A case is a valid file changed by a hypothesis
draw: its bytes (cut, bits flipped, bytes spliced in, a nasty fragment inserted, a part repeated) or, for the
files that are JSON or YAML, one value replaced by a hostile one (a huge, negative, non-finite or wrong-typed
value, a deep or wide structure). Framed files (``.pacp``, updates) are also tried with their checksum
recomputed, so that the checks behind it are reached. Every case must end in success or in the reader's
one-line error (:func:`judge`); through the CLI (:func:`judge_cli`) in exit status 0 or 2, one line, nothing
written on refusal, within :data:`CLI_TIMEOUT_S` seconds.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import struct
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[1]
#: A CLI case that runs longer than this hangs.
CLI_TIMEOUT_S = 120
#: The longest one-line error accepted.
MAX_MESSAGE = 600

NASTY = [b"[" * 3000, b"{" * 3000, b"&a [*a, *a, *a]", b"*a", b"!!python/object:os.system {}", b"NaN", b"1e999",
         b"-1", b"0", b"null", b"true", b'"', b"\\", b"\x00", b"\xff\xfe", b"1" * 5000, b"- ", b": ", b"\n", b"'",
         b"---", b"<<: *a", b"\t", b"]", b"}", b"%YAML 1.1", b'"' + b"x" * 70_000 + b'"']
HOSTILE_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.sampled_from([0, -1, 10**400, 2**63, 1e308, -0.0]),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12), st.sampled_from(["shipped", "", "x" * 5000]))
HOSTILE_VALUES = st.recursive(HOSTILE_SCALARS, lambda inner: st.lists(inner, max_size=4)
                              | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=8)


def mutate_bytes(draw, data: bytes) -> bytes:
    """``data`` damaged one of five ways (hypothesis ``draw``)."""
    kind = draw(st.sampled_from(["truncate", "flip", "splice", "nasty", "repeat"]))
    raw = bytearray(data)
    if kind == "truncate":
        return bytes(raw[: draw(st.integers(0, max(len(raw) - 1, 0)))])
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(raw)
    i = draw(st.integers(0, len(raw)))
    if kind == "splice":
        raw[i:i] = draw(st.binary(min_size=1, max_size=64))
    elif kind == "nasty":
        raw[i:i] = draw(st.sampled_from(NASTY))
    else:
        j = draw(st.integers(i, min(len(raw), i + 64)))
        raw[i:i] = bytes(raw[i:j]) * draw(st.integers(2, 200))
    return bytes(raw)


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, prefix + (key,))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from _paths(item, prefix + (i,))


def mutate_value(draw, value):
    """``value`` (parsed JSON or YAML) with one node replaced by a hostile value, deleted, or given an extra key."""
    path = draw(st.sampled_from(list(_paths(value))))
    if not path:
        return draw(HOSTILE_VALUES)
    parent = value
    for key in path[:-1]:
        parent = parent[key]
    kind = draw(st.sampled_from(["replace", "replace", "delete", "extra"]))
    if kind == "delete":
        del parent[path[-1]]
    elif kind == "extra" and isinstance(parent, dict):
        parent[draw(st.text(max_size=8))] = draw(HOSTILE_VALUES)
    else:
        parent[path[-1]] = draw(HOSTILE_VALUES)
    return value


@dataclass
class Reader:
    """One reader: a valid file, how to read one in this process, and the command line that reads one."""

    name: str
    suffix: str
    seed: bytes
    read: Callable[[Path], object]
    #: the pacp command (or a script and its arguments) reading PATH, writing under OUT
    cli: Callable[[Path, Path], list[str]]
    parse: Callable[[bytes], object] | None = None
    dump: Callable[[object], bytes] | None = None
    #: re-frames damaged content so that the checks behind a checksum are reached
    reframe: Callable[[bytes], bytes] | None = None
    errors: tuple = ()
    #: where the case's file goes (a name inside a copy of a folder, for the export's files)
    place: Callable[[bytes, Path], Path] | None = None
    #: runs the command line in this process, returning its exit status (default: pacp's main)
    run: Callable[[list[str]], int] | None = None

    def case(self, draw) -> bytes:
        """One hostile file (hypothesis ``draw``)."""
        kinds = ["bytes"] + (["value"] if self.parse else []) + (["reframed"] if self.reframe else [])
        kind = draw(st.sampled_from(kinds))
        if kind == "value":
            return self.dump(mutate_value(draw, self.parse(self.seed)))
        damaged = mutate_bytes(draw, self.seed)
        return self.reframe(damaged) if kind == "reframed" else damaged

    def write(self, data: bytes, folder: Path) -> Path:
        """The case's file, written for reading (in ``folder``)."""
        if self.place is not None:
            return self.place(data, folder)
        path = folder / f"case{self.suffix}"
        path.write_bytes(data)
        return path


@dataclass
class Outcome:
    refused: bool
    message: str
    seconds: float
    max_rss_mb: float = 0.0
    extra: dict = field(default_factory=dict)


def judge(reader: Reader, data: bytes, folder: Path) -> Outcome:
    """Reads the case in this process: success, or one of the reader's errors as one short line (anything else
    propagates: a traceback is a failure)."""
    from pacp_codec.errors import PacpError

    path = reader.write(data, folder)
    start = time.perf_counter()
    try:
        reader.read(path)
    except (PacpError, *reader.errors) as exc:
        message = str(exc)
        assert "\n" not in message and 0 < len(message) <= MAX_MESSAGE, message[:2000]
        return Outcome(True, message, time.perf_counter() - start)
    return Outcome(False, "", time.perf_counter() - start)


_CHILD = ("import sys\n"
          "sys.argv = sys.argv[1:]\n"
          "try:\n"
          "    if sys.argv[0] == 'pacp':\n"
          "        from pacp_cli.main import main\n"
          "        code = main(sys.argv[1:])\n"
          "    else:\n"
          "        import runpy\n"
          "        try:\n"
          "            runpy.run_path(sys.argv[0], run_name='__main__')\n"
          "            code = 0\n"
          "        except SystemExit as exc:\n"
          "            code = exc.code if isinstance(exc.code, int) else 1\n"
          "finally:\n"  # VmHWM: this process's own peak (ru_maxrss would count the parent's memory at the fork)
          "    hwm = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')]\n"
          "    sys.stderr.write(f'\\n#maxrss {hwm[0] if hwm else 0}\\n')\n"
          "sys.exit(code)\n")


def judge_cli(reader: Reader, data: bytes, folder: Path) -> Outcome:
    """Runs the reader's command on the case in a fresh process: exit 0, or 2 with one line on stderr, no
    traceback and nothing written; returns its time and peak memory."""
    path = reader.write(data, folder)
    out = folder / "out"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    argv = [sys.executable, "-c", _CHILD, *reader.cli(path, out)]
    with open(folder / "stderr.txt", "w+b") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, cwd=folder,
                                env=os.environ | {"OMP_NUM_THREADS": "1"})
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - start > CLI_TIMEOUT_S:
                proc.kill()
                os.wait4(proc.pid, 0)
                proc.returncode = -9
                raise AssertionError(f"{reader.name}: the command ran past {CLI_TIMEOUT_S} s: {argv[3:]}")
            time.sleep(0.02)
        seconds = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        text = err.read().decode("utf-8", "replace")
    stderr, _, rss = text.rpartition("\n#maxrss ")
    check_exit(reader, proc.returncode, stderr, out)
    return Outcome(proc.returncode == 2, stderr.strip(), seconds, int(rss.split()[0]) / 1024 if rss.strip() else 0.0)


def judge_main(reader: Reader, data: bytes, folder: Path) -> Outcome:
    """:func:`judge_cli`'s checks on the command run in this process (no fresh process: quick)."""
    import contextlib
    import io

    from pacp_cli.main import main

    path = reader.write(data, folder)
    out = folder / "out"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    argv = reader.cli(path, out)
    err = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = reader.run(argv) if reader.run else main(argv[1:])
    check_exit(reader, code, err.getvalue(), out)
    return Outcome(code == 2, err.getvalue().strip(), time.perf_counter() - start)


def check_exit(reader: Reader, code: int, stderr: str, out: Path) -> None:
    """Exit 0, or 2 with one line on stderr (warnings aside) and nothing under ``out``; never a traceback."""
    stderr = stderr.strip()
    assert code in (0, 2) and "Traceback" not in stderr, f"{reader.name}: exit {code}\n{stderr[-3000:]}"
    if code == 2:
        lines = [line for line in stderr.splitlines() if "warning" not in line.lower()]
        assert len(lines) == 1 and len(lines[0]) <= MAX_MESSAGE + 200, stderr[-3000:]
        assert not any(out.iterdir()), f"{reader.name}: refused, but wrote {sorted(p.name for p in out.iterdir())}"


# ----------------------------------------------------------------------------------------------
# The readers


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack(">I", zlib.crc32(body))


def pacp_readers(folder: Path) -> list[Reader]:
    """``.pacp`` files, decoded by the shipped codec (``pacp decode``): a version-3 file (the shipped causal-context
    coder) and a version-2 file (the factorized coder, which the shipped codec still reads)."""
    from pacp_codec.checkpoint import load_model
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
    from pacp_codec.image import load_image

    codec = Codec.from_checkpoint()
    factorized = Codec(*load_model(DEFAULT_CHECKPOINT))
    image = load_image(REPO / "samples" / "dashcam_000.png")[:48, :64].copy()
    return [Reader(name, ".pacp", coder.compress(image, 0.01), lambda p: codec.decompress(p.read_bytes()),
                   lambda p, out: ["pacp", "decode", str(p), str(out / "x.png")],
                   reframe=lambda d: _with_crc(d[:-4]) if len(d) > 4 else d)
            for name, coder in (("pacp", codec), ("pacp v2", factorized))]


def update_reader(folder: Path) -> Reader:
    """Update files of a tiny random base with context tables (``pacp apply``): the seed moves a few weights,
    carries a λ table and the base's tables with their CDFs refitted to two frames."""
    import torch

    from pacp_codec.checkpoint import model_id, save_model
    from pacp_codec.context import context_path
    from pacp_codec.context_file import save_tables
    from pacp_codec.image import load_image, to_tensor
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder
    from pacp_codec.update import (adapted_names, apply_update, decode_update, encode_update, fresh_copy, make_update,
                                   quantization_steps)
    from pacp_training.context_adapt import adapt_tables
    from pacp_training.context_fit import fit_context_tables

    torch.manual_seed(0)
    base = ModulatedAutoencoder(MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932)).eval()
    steps = quantization_steps(base, adapted_names(base, ["all"]))
    adapted = fresh_copy(base)
    with torch.no_grad():
        weight = dict(adapted.named_parameters())["g_s.0.weight"].view(-1)
        weight[:5] += 3 * steps["g_s.0.weight"]
    frames = [load_image(REPO / "samples" / f"dashcam_{i:03d}.png")[:64, :64].copy() for i in (0, 60)]
    base_tables = fit_context_tables(base, model_id(base), [to_tensor(f) for f in frames], bands=2, bins=4)
    tables = adapt_tables(base_tables, adapted, frames, model_id(adapted), prior=4.0, min_saving=0.0)
    table = {"lmbdas": [0.002, 0.01, 0.09], "bpps": [0.1, 0.3, 0.9], "psnrs": [24.0, 27.0, 30.0]}
    seed = encode_update(make_update(base, adapted, ["all"], steps, {"relative": 0.1, "small": 5e-4}, table,
                                     context=tables, base_context=base_tables))
    save_model(base, folder / "base.safetensors")
    save_tables(base_tables, context_path(folder / "base.safetensors"))
    return Reader("update", ".pacpu", seed,
                  lambda p: apply_update(base, decode_update(p.read_bytes(), base, base_tables)),
                  lambda p, out: ["pacp", "apply", str(p), "--out", str(out / "m.safetensors"),
                                  "--checkpoint", str(folder / "base.safetensors")],
                  reframe=lambda d: _with_crc(d[:-4]) if len(d) > 4 else d)


def _yaml_dump(value) -> bytes:
    return yaml.safe_dump(value, sort_keys=False, allow_unicode=True).encode("utf-8")


def _yaml_parse(data: bytes):
    return yaml.safe_load(data)


def scenario_reader(folder: Path) -> Reader:
    """Scenario YAML (``pacp optimize``), from the shipped small scenario."""
    from pacp_optimizer.scenario import load_scenario

    seed = (REPO / "configs" / "scenarios" / "small.yaml").read_bytes()
    return Reader("scenario", ".yaml", seed, load_scenario,
                  lambda p, out: ["pacp", "optimize", "--scenario", str(p), "--out", str(out / "o"), "--seeds", "1"],
                  parse=_yaml_parse, dump=_yaml_dump)


def config_reader(folder: Path) -> Reader:
    """Training config YAML (``pacp train --print-config``), from configs/smoke.yaml with absolute data folders."""
    from pacp_training.config import load_config

    value = yaml.safe_load((REPO / "configs" / "smoke.yaml").read_text())
    value["data"]["train"] = value["data"]["val"] = str(REPO / "samples")
    return Reader("config", ".yaml", _yaml_dump(value), load_config,
                  lambda p, out: ["pacp", "train", "--config", str(p), "--print-config", "--out", str(out / "run")],
                  parse=_yaml_parse, dump=_yaml_dump)


def _json_dump(value) -> bytes:
    return json.dumps(value).encode("utf-8")


def lut_reader(folder: Path) -> Reader:
    """λ tables (``pacp encode --bpp --lut``), from the shipped model's table."""
    from pacp_codec.lambda_table import SHIPPED_TABLE, LambdaTable

    from pacp_codec.image import load_image, save_image

    image = folder / "crop.png"
    save_image(load_image(REPO / "samples" / "dashcam_000.png")[:64, :96].copy(), image)
    return Reader("lut", ".json", SHIPPED_TABLE.read_bytes(), LambdaTable.load,
                  lambda p, out: ["pacp", "encode", str(image), str(out / "x.pacp"), "--bpp", "0.5", "--lut", str(p)],
                  parse=json.loads, dump=_json_dump)


def export_readers(folder: Path) -> list[Reader]:
    """The export folder's files as the standalone decoder reads them: MANIFEST.json and entropy_model.npz (each
    with the manifest's SHA-256 fixed up, so that the file itself is read), and the .pacp file it decodes."""
    import torch

    from pacp_codec.checkpoint import model_id
    from pacp_codec.codec import Codec
    from pacp_codec.export import CONTEXT_FILE, _sha256, load_scripts, write_export
    from pacp_codec.image import load_image, to_tensor
    from pacp_codec.models import MAEConfig, ModulatedAutoencoder
    from pacp_training.context_fit import fit_context_tables

    torch.manual_seed(0)
    model = ModulatedAutoencoder(MAEConfig(N=16, M=24, hidden=16, lmbda_min=0.0018, lmbda_max=0.0932)).eval()
    image = load_image(REPO / "samples" / "dashcam_000.png")[:32, :48].copy()
    crops = [to_tensor(load_image(REPO / "samples" / f"dashcam_{i:03d}.png")[:64, :64].copy()) for i in (0, 60)]
    tables = fit_context_tables(model, model_id(model), crops, bands=2, bins=4)
    export = folder / "export"
    write_export(model, export, context=tables)
    decoder, _ = load_scripts(export)
    pacp_seed = Codec(model, precision="fp32", context=tables).compress(image, 0.01)
    (folder / "seed.pacp").write_bytes(pacp_seed)
    v2_seed = Codec(model, precision="fp32").compress(image, 0.01)
    manifest = json.loads((export / "MANIFEST.json").read_text())

    def copy_with(name: str, data: bytes, where: Path) -> Path:
        """A copy of the export (links to its big files) with ``name`` replaced by ``data``, its SHA-256 fixed."""
        target = where / "export_case"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(export, target, copy_function=os.link)
        (target / name).unlink()
        (target / name).write_bytes(data)
        if name != "MANIFEST.json":
            edited = json.loads(json.dumps(manifest))
            edited["files"][name]["sha256"] = _sha256(target / name)
            (target / "MANIFEST.json").unlink()
            (target / "MANIFEST.json").write_text(json.dumps(edited))
        return target

    def read_folder(target: Path, pacp: Path):
        return decoder.decode(decoder.Export(target, ("latent_gain", "synthesis")), pacp.read_bytes())

    def script(target: Path, pacp: Path, out: Path) -> list[str]:
        return [str(target / "standalone_decode.py"), str(pacp), str(out / "x.png"), "--export", str(target)]

    errors = (decoder.PacpError,)
    run = lambda argv: decoder.run_main("standalone_decode.py", decoder.main, argv[1:])  # noqa: E731
    npz = (export / "entropy_model.npz").read_bytes()
    return [
        Reader("export manifest", "", (export / "MANIFEST.json").read_bytes(),
               lambda t: read_folder(t, folder / "seed.pacp"), lambda t, out: script(t, folder / "seed.pacp", out),
               parse=json.loads, dump=_json_dump, errors=errors, run=run,
               place=lambda data, where: copy_with("MANIFEST.json", data, where)),
        Reader("export entropy model", "", npz, lambda t: read_folder(t, folder / "seed.pacp"),
               lambda t, out: script(t, folder / "seed.pacp", out), errors=errors, run=run,
               place=lambda data, where: copy_with("entropy_model.npz", data, where)),
        Reader("export context tables", "", (export / CONTEXT_FILE).read_bytes(),
               lambda t: read_folder(t, folder / "seed.pacp"), lambda t, out: script(t, folder / "seed.pacp", out),
               errors=errors, run=run, place=lambda data, where: copy_with(CONTEXT_FILE, data, where)),
    ] + [Reader(name, ".pacp", seed, lambda p: read_folder(export, p), lambda p, out: script(export, p, out),
                errors=errors, run=run, reframe=lambda d: _with_crc(d[:-4]) if len(d) > 4 else d)
         for name, seed in (("export .pacp", pacp_seed), ("export .pacp v2", v2_seed))]


READERS = {"pacp": pacp_readers, "update": update_reader, "scenario": scenario_reader, "config": config_reader,
           "lut": lut_reader, "export": export_readers}


def peak_rss_mb() -> float:
    """This process's peak resident memory so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
