"""Command-line arguments that several sub-commands share."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from pacp_codec.precision import PRECISION_CHOICES


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--checkpoint`` and ``--precision``, the two arguments of :meth:`pacp_codec.codec.Codec.from_checkpoint`."""
    p.add_argument("--checkpoint", help="model file or training checkpoint (default: the shipped model)")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default="auto",
                   help="arithmetic of the transforms (default auto: bf16 on CPUs with AMX or AVX512-BF16, else fp32)")


def add_threads_argument(p: argparse.ArgumentParser) -> None:
    """``--threads N`` for :func:`pacp_codec.runtime.torch_threads`."""
    p.add_argument("--threads", type=int, metavar="N", default=1,
                   help="CPU threads for PyTorch (default 1: on a shared CPU more threads contend and run several times slower)")


def output_folder(path: str) -> Path:
    """Checks an --out argument; the folder itself is created only once results are ready."""
    from pacp_codec.errors import ConfigError

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    return out


def add_files_arguments(p: argparse.ArgumentParser, inputs_help: str, output_help: str) -> None:
    """The positional ``IN... OUT`` of a command that converts files one to one (:func:`file_pairs`)."""
    p.add_argument("inputs", nargs="+", metavar="IN", help=inputs_help)
    p.add_argument("output", metavar="OUT", help=output_help)


def file_pairs(inputs: list[str], output: str, folder_files: Callable[[Path], list[Path]],
               suffix: str) -> tuple[list[tuple[Path, Path]], Path | None]:
    """Each input file with the path of its output, for the arguments ``IN... OUT``; and the output folder.

    One input that is not a folder, and an OUT that is not an existing
    folder: OUT is its output file, and the folder is None (the command
    reports a missing input as it reads it). Otherwise - several inputs, a
    folder (which stands for the files ``folder_files`` lists in it), or an
    existing folder as OUT - OUT is the output folder, and each file's output is
    ``OUT/NAME{suffix}`` (NAME: the file's name without its extension); the
    caller creates the folder when it writes the first output. Raises
    :class:`~pacp_codec.errors.ConfigError`, before any input is read, for a
    missing one, an OUT that exists and is not a folder, or two inputs that
    would have one output.
    """
    from pacp_codec.errors import ConfigError

    paths = [Path(name) for name in inputs]
    if len(paths) == 1 and not paths[0].is_dir() and not Path(output).is_dir():
        return [(paths[0], Path(output))], None
    for path in paths:
        if not path.exists():
            raise ConfigError(f"{path}: no such file or folder")
    folder = Path(output)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder (with several inputs or a folder, OUT is a folder)")
    pairs, source = [], {}
    for f in (f for path in paths for f in (folder_files(path) if path.is_dir() else [path])):
        target = folder / f"{f.stem}{suffix}"
        if target in source:
            raise ConfigError(f"{source[target]} and {f} would both be written to {target}")
        source[target] = f
        pairs.append((f, target))
    return pairs, folder
