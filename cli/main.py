"""The ``pacp`` command line.

Every sub-command is a module of :mod:`pacp_cli.commands` with
``add_arguments``/``run``; building the parser imports only those modules,
which import the packages they drive when they run. Errors caused by the user's input
(:class:`~pacp_codec.errors.PacpError`) are printed as one line and exit with
status 2; nothing is left half-written, since every output is written atomically.
A reader that closes standard output early (``pacp ... | head``) ends the command
quietly with status 141, as the shell reports a command stopped by SIGPIPE.
Every command runs with :func:`~pacp_codec.runtime.tune_malloc`'s settings.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import sys
import warnings
from typing import Callable

from pacp_codec.errors import PacpError
from pacp_codec.runtime import tune_malloc

#: sub-command (the module pacp_cli.commands.NAME) -> one-line help
COMMANDS = {
    "encode": "compress images into .pacp files",
    "decode": "decode .pacp files into images",
    "info": "show the header of a .pacp file",
    "export": "the codec as TorchScript / torch.export files and standalone encode/decode scripts that run without pacp",
    "lut": "measure the λ table G(r) of a model on a calibration folder or a scenario's cameras",
    "rebuild": "rebuild every shipped file stamped with the model's id (λ tables, measurements) from its declared inputs",
    "eval": "R-D evaluation against JPEG, WebP, AVIF, JPEG XL, JPEG 2000: rd.json, plots, report.html",
    "compare": "compare two R-D evaluations (rd.json): BD-rate and BD-quality of B against A",
    "crossovers": "where the MAE's mean R-D curve crosses JPEG's, and the gaps at given rates",
    "demo": "compress the bundled sample images and report quality beside JPEG",
    "train": "train the modulated autoencoder from a YAML config",
    "context-fit": "fit a model's causal-context entropy tables (version-3 files) to training images",
    "revive": "revive a model's dead latent channels (a step of the default recipe)",
    "frames": "cut frames of a video into PNGs (RSU fine-tuning data)",
    "finetune": "adapt a model to one camera from a few frames (RSU); write it, its λ table and the coded update",
    "apply": "apply an RSU update (pacp finetune's update.pacpu) to its base model",
    "optimize": "priority-aware link/rate allocation (Algorithm 2) for a scenario, or the paper's sweeps",
    "pipeline": "scenario → allocation → codec at each link's ratio → decode, on the sample frames: bits, PSNR, fit",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pacp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module = f"pacp_cli.commands.{name.replace('-', '_')}"
        p.set_defaults(module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def one_line_warnings() -> None:
    """Warnings print as ``warning: message``, without the source line; PyTorch's own
    deprecation notice for ``torch.jit.script`` (called at import by torch_geometric, which
    CompressAI's package ``__init__`` imports where CompressAI is used whole, as by
    ``compressai.zoo``; pacp_codec skips it: :mod:`pacp_codec.compressai_import`) is hidden."""
    warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*deprecated", category=FutureWarning)
    warnings.formatwarning = lambda msg, cat, *a, **k: f"warning: {msg}\n"


def main(argv: list[str] | None = None) -> int:
    one_line_warnings()  # before build_parser imports the sub-commands' modules
    tune_malloc()
    args = build_parser().parse_args(argv)
    return _exit_status(f"pacp {args.command}", lambda: importlib.import_module(args.module).run(args))


def run_guarded(name: str, run: Callable[[], int | None], malloc: bool = True) -> int:
    """Runs ``run()`` as ``pacp`` runs a sub-command; ``name`` prefixes messages.

    The scripts in ``scripts/`` end with ``sys.exit(run_guarded(...))``, so a user
    error, a warning or ``| head`` behaves there as it does in ``pacp``, and
    they run with its allocator settings unless ``malloc`` is False.
    """
    one_line_warnings()
    if malloc:
        tune_malloc()
    return _exit_status(name, run)


def _exit_status(name: str, run: Callable[[], int | None]) -> int:
    """``run()``'s status, or that of the module docstring for a user error, Ctrl-C or a closed stdout."""
    try:
        return run() or 0
    except PacpError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        if not _stdout_closed():
            raise  # a pipe of our own (e.g. a range-decoder child) broke: a real error
        # Python would report the unflushed output again at exit: point stdout at /dev/null
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def _stdout_closed() -> bool:
    """Whether standard output is a pipe or socket whose reader has gone."""
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))
    except (OSError, ValueError):  # stdout closed or not a file
        return False


if __name__ == "__main__":
    sys.exit(main())
