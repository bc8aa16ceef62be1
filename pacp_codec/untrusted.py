"""Parsing the JSON of files handed to pacp: every one is hostile input. Imports no torch.

:func:`parse_json` refuses, before the parser sees it, a text over a size limit
or nested deeper than a bound (``[[[[...`` would otherwise exhaust the parser's
recursion or the memory of whatever walks the result), and turns every parse
failure into one line that names the file and quotes at most a short excerpt
(:func:`excerpt`). It is the one JSON reader for λ tables, export manifests,
a model file's metadata and an update's header.
"""

from __future__ import annotations

import json
import math
import os
import re
import reprlib
from pathlib import Path


from .errors import ConfigError, PacpError

#: Largest JSON text :func:`read_json` reads (bytes): a λ table or a manifest is a few kB.
MAX_JSON_BYTES = 1 << 20
#: Largest result record read (rd.json of an evaluation, published reference curves): rd.json is under 1 MB.
MAX_RECORD_BYTES = 4 << 20
#: Deepest nesting of ``[`` and ``{`` accepted: the project's files nest 4 deep at most.
MAX_JSON_DEPTH = 32
#: Characters of a bad value a message quotes at most.
EXCERPT_CHARS = 60

#: A JSON string, or an unterminated one to the end of the text: it always matches where it starts, so the
#: scan is linear (a pattern that could fail would retry from every later quote: quadratic).
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*(?:"|\\?\Z)', re.S)
_ONE_KIND = bytes.maketrans(b"{}", b"[]")
_NOT_BRACKET = bytes(sorted(set(range(256)) - set(b"[]{}")))


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """``value`` as a message quotes a value read from a file: its ``repr`` cut to ``limit`` characters (ending
    in ``...`` when cut), built by :mod:`reprlib` so that a huge, deeply nested or alias-expanded value
    (YAML's "billion laughs") costs no more than a short one: three levels, a few items of each."""
    try:
        text = _REPR.repr(value)
    except ValueError:  # an integer of more digits than Python converts to text
        return f"<{type(value).__name__} too long to show>"
    return text if len(text) <= limit else f"{text[: limit - 3]}..."


def key_names(keys, limit: int = 8) -> str:
    """Mapping keys read from a file as a message lists them: each itself when it is a short printable name,
    else its :func:`excerpt`; at most ``limit`` of them, then how many more."""
    keys = list(keys)
    shown = [k if isinstance(k, str) and k.isprintable() and 0 < len(k) <= 40 else excerpt(k, 30) for k in keys[:limit]]
    return ", ".join(shown) + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict, _REPR.maxset = 3, 6, 6, 6, 6
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 4 * EXCERPT_CHARS, 4 * EXCERPT_CHARS, 4 * EXCERPT_CHARS


def nesting_depth(data: bytes, stop: int = MAX_JSON_DEPTH) -> int:
    """The deepest nesting of ``[``/``{`` in JSON text, strings skipped: exact for valid JSON, an upper
    bound for any other text; the count stops a little above ``stop`` (so a deep text costs little)."""
    brackets = _STRING.sub(b"", data).translate(_ONE_KIND, _NOT_BRACKET)
    matched = 0
    while b"[]" in brackets and matched <= stop:  # each pass removes the innermost pairs: one level
        brackets = brackets.replace(b"[]", b"")
        matched += 1
    return matched + brackets.count(b"[")  # the opened ones never closed can add to any level


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(data: bytes | str, what: str, error: type[PacpError] = ConfigError, max_bytes: int = MAX_JSON_BYTES,
               max_depth: int = MAX_JSON_DEPTH) -> object:
    """The value of the JSON text ``data``; ``error`` naming ``what`` (a file, "the update's header") if it is
    longer than ``max_bytes``, nested deeper than ``max_depth``, not UTF-8, or not JSON. Size and depth are
    checked before parsing."""
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogatepass")
    if len(data) > max_bytes:
        raise error(f"{what}: {len(data):,} bytes of JSON, more than the {max_bytes:,} accepted")
    depth = nesting_depth(data, max_depth)
    if depth > max_depth:
        raise error(f"{what}: JSON nested {depth} deep, more than the {max_depth} accepted")
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as exc:
        raise error(f"{what}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise error(f"{what}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except (RecursionError, ValueError) as exc:  # ValueError: an integer too long to convert
        raise error(f"{what}: unreadable JSON ({excerpt(str(exc))})") from None


def read_bounded(path: str | os.PathLike, what: str, error: type[PacpError] = ConfigError,
                 max_bytes: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of the regular file ``path``; ``error`` naming it if it is missing, not a regular file (a
    device or a pipe could be endless), or larger than ``max_bytes`` (checked before reading, and the read
    stops there)."""
    path = Path(path)
    try:
        if not path.is_file():
            raise error(f"{path}: no such {what}")
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise error(f"{path}: more than the {max_bytes:,} bytes a {what} may have")
    return data


def read_json(path: str | os.PathLike, what: str, error: type[PacpError] = ConfigError,
              max_bytes: int = MAX_JSON_BYTES) -> object:
    """The value of the JSON file ``path`` (:func:`parse_json`), read by :func:`read_bounded`."""
    return parse_json(read_bounded(path, what, error, max_bytes), str(path), error, max_bytes)


def is_number(value: object) -> bool:
    """Whether a parsed value is a finite real number (an int or a float, not a bool; an integer too large
    for a float is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False
