"""The ``pacp`` command line.

Every sub-command lives next to the code it drives and registers itself here
with ``add_arguments``/``run``. Errors caused by the user's input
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

from .errors import PacpError
from .runtime import tune_malloc

#: sub-command -> (module with add_arguments/run, one-line help)
COMMANDS = {
    "encode": ("pacp_codec.commands.encode", "compress an image into a .pacp file"),
    "decode": ("pacp_codec.commands.decode", "decode a .pacp file into an image"),
    "info": ("pacp_codec.commands.info", "show the header of a .pacp file"),
    "lut": ("pacp_eval.calibrate", "measure the λ table G(r) of a model on a calibration folder"),
    "eval": ("pacp_eval.cli", "R-D evaluation against JPEG, WebP, AVIF, JPEG 2000: rd.json, plots, report.html"),
    "demo": ("pacp_eval.demo", "compress the bundled sample images and report quality beside JPEG"),
    "train": ("pacp_training.cli", "train the modulated autoencoder from a YAML config"),
    "frames": ("pacp_training.frames", "cut frames of a video into PNGs (RSU fine-tuning data)"),
    "optimize": ("pacp_optimizer.cli", "priority-aware link/rate allocation (Algorithm 2) for a scenario, or the paper's sweeps"),
    "pipeline": ("pacp_eval.pipeline", "scenario → allocation → codec at each link's ratio → decode, on the sample frames: bits, PSNR, fit"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pacp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def one_line_warnings() -> None:
    """Warnings print as ``warning: message``, without the source line; PyTorch's own
    deprecation notice for ``torch.jit.script`` (called at import by torch_geometric, which
    CompressAI imports) is hidden."""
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
