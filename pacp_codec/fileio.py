"""File output: atomic writes (a crash or an error never leaves a half-written file
behind), and paths as the files that ship record them (no trace of the machine they were made on)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Callable

#: The folder holding the pacp_codec package: the repository root of a source checkout.
REPO_ROOT = Path(__file__).resolve().parents[1]


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> None:
    """Calls ``write(tmp_path)`` and renames the result to ``path`` only if it succeeded.

    The temporary file lives in the target folder (so the rename is atomic),
    is flushed to disk before the rename, and gets the permissions a plain
    ``open()`` would give.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)

    atomic_write(path, write)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def recorded_path(path: str | os.PathLike) -> str:
    """``path`` as a file meant to ship records it, without the machine's folders above the repository.

    Relative to the repository root when inside it (``pacp_codec/pretrained/mae_default.safetensors``);
    else relative to the folder the repository sits in when inside that (``shared/data/kodak`` for a
    data tree beside the checkout); else the file or folder name alone. A relative ``path`` is taken
    from the working directory. Separators are ``/``.
    """
    resolved = Path(path).resolve()
    for base in (REPO_ROOT, REPO_ROOT.parent):
        if base != Path(base.anchor) and resolved.is_relative_to(base):
            return resolved.relative_to(base).as_posix()
    return resolved.name


def recorded_paths(value: Any) -> Any:
    """``value`` (a string, path, or JSON-like dicts and lists of them) with each absolute path in it,
    also one after an option's ``=`` (``--out=/x``), as :func:`recorded_path` gives it; other values unchanged.

    For what holds paths among other strings: a command line (``sys.argv``), a model's provenance.
    """
    if isinstance(value, dict):
        return {k: recorded_paths(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [recorded_paths(v) for v in value]
    if isinstance(value, os.PathLike):
        return recorded_path(value)
    if isinstance(value, str):
        option, eq, rest = value.partition("=")
        if eq and option.startswith("-") and os.path.isabs(rest):
            return f"{option}={recorded_path(rest)}"
        if os.path.isabs(value):
            return recorded_path(value)
    return value
