"""``pacp rebuild``: rebuild every shipped file stamped with the shipped model's id, from its declared inputs.

The files and their commands are declared in ``configs/rebuild/artefacts.yaml``
(package data ``pacp_configs``): ``tables`` (the shipped λ table, each
codec-coupled scenario's table built by ``pacp lut --scenario`` from that
scenario's own cameras) and ``measurements`` (the evaluations in ``results/``,
whose figures the docs quote). Each entry's ``command`` is a ``pacp`` command
or a ``python scripts/...`` one, run in the repository root (where the declared
inputs, such as ``../shared/data``, are found). The model's causal-context
tables (``pacp context-fit``) come first when declared: the λ tables are
measured with them. After a table is written its model id is checked: a
context-table file's against the weights' id, a λ table's against the id the
codec's files carry (the weights' and the context tables' together,
:attr:`pacp_codec.codec.Codec.model_id`).

    pacp rebuild [--measurements] [--only OUT ...] [--list] [--artefacts FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

from pydantic import BaseModel, Field

from pacp_codec.schema import STRICT

#: The declarations of the installed (or checked-out) pacp.
ARTEFACTS = Path(str(files("pacp_configs"))) / "rebuild" / "artefacts.yaml"


class Artefact(BaseModel):
    """One model-stamped file, the files written beside it, and the command that rebuilds them."""

    model_config = STRICT
    out: str = Field(min_length=1)
    also: list[str] = []
    command: list[str] = Field(min_length=2)


class Artefacts(BaseModel):
    model_config = STRICT
    tables: list[Artefact]
    measurements: list[Artefact] = []


def load_artefacts(path: str | Path = ARTEFACTS) -> Artefacts:
    """The declarations in ``path``, checked (:class:`Artefacts`)."""
    from pacp_codec.schema import validate
    from pacp_codec.yamlio import load_yaml

    return validate(Artefacts, load_yaml(path, "artefact list"), str(path), root="section")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--measurements", action="store_true", help="also the measurements in results/ (hours)")
    p.add_argument("--only", nargs="+", metavar="OUT", help="only the entries writing these files")
    p.add_argument("--list", action="store_true", help="print the entries and their commands, run nothing")
    p.add_argument("--artefacts", default=str(ARTEFACTS), metavar="YAML",
                   help="the declarations (default: configs/rebuild/artefacts.yaml)")
    p.add_argument("--root", metavar="DIR", help="where the commands run (default: the repository root)")


def _run(command: list[str], root: Path) -> None:
    """A declared command, run in ``root``: ``pacp ...`` in this process, ``python ...`` in a child."""
    from pacp_codec.errors import ConfigError

    from ..main import main

    with contextlib.chdir(root):
        if command[0] == "pacp":
            status = main(command[1:])
        elif command[0] == "python":
            status = subprocess.run([sys.executable, *command[1:]]).returncode
        else:
            raise ConfigError(f"a declared command starts with pacp or python, got {command[0]!r}")
    if status != 0:
        raise ConfigError(f"{' '.join(command)}: exit status {status}")


def run(args: argparse.Namespace) -> int:
    from pacp_codec.checkpoint import load_model, model_id
    from pacp_codec.codec import DEFAULT_CHECKPOINT, Codec
    from pacp_codec.context_file import load_tables
    from pacp_codec.errors import ConfigError
    from pacp_codec.fileio import REPO_ROOT
    from pacp_codec.lambda_table import LambdaTable

    declared = load_artefacts(args.artefacts)
    root = Path(args.root) if args.root else REPO_ROOT
    entries = [("table", a) for a in declared.tables]
    entries += [("measurement", a) for a in declared.measurements if args.measurements or args.list]
    if args.only:
        unknown = sorted(set(args.only) - {a.out for _, a in entries})
        if unknown:
            raise ConfigError(f"--only {', '.join(unknown)}: not declared in {args.artefacts}")
        entries = [(kind, a) for kind, a in entries if a.out in args.only]
    for kind, artefact in entries:
        print(f"{kind} {artefact.out}{' (and ' + ', '.join(artefact.also) + ')' if artefact.also else ''}: "
              f"{' '.join(artefact.command)}", flush=True)
    if args.list:
        return 0
    weights = model_id(load_model(DEFAULT_CHECKPOINT)[0]).hex()
    for kind, artefact in entries:
        _run(artefact.command, root)
        if kind != "table":
            continue
        if artefact.out.endswith(".safetensors"):  # context tables: stamped with the weights they were fitted to
            stamp, expected = load_tables(root / artefact.out).model_id.hex(), weights
        else:  # read after any refit of the context tables: the id the codec's files now carry
            stamp, expected = LambdaTable.load(root / artefact.out).model_id, Codec.from_checkpoint().model_id.hex()
        if stamp != expected:
            raise ConfigError(f"{artefact.out}: written with model {stamp}, the shipped model is {expected}")
    print(f"rebuilt {len(entries)} file(s) for model {weights} ({Codec.from_checkpoint().model_id.hex()} with its "
          "context tables)")
    return 0
