"""The one place pacp parses YAML: :func:`load_yaml`, for training configs and scenarios alike.

Every file is hostile input. Before a document is built, its size is checked
(:data:`MAX_YAML_BYTES`, before reading) and its events are scanned: nesting
deeper than :data:`MAX_YAML_DEPTH`, more than :data:`MAX_YAML_ALIASES`
aliases, more than :data:`MAX_YAML_NODES` nodes once the aliases are expanded
(a "billion laughs" file is a few hundred bytes of nested aliases) and any tag
but YAML's standard ones (``!!python/object``) are refused. So what is built,
and what the validators walk and quote, is small. Every failure is one line
naming the file, quoting at most a short excerpt.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import ConfigError
from .untrusted import excerpt, read_bounded

#: Largest YAML file read (bytes): a config or a scenario is a few kB.
MAX_YAML_BYTES = 256 << 10
#: Deepest nesting of mappings and sequences: the project's files nest 3 deep.
MAX_YAML_DEPTH = 32
#: Most aliases (``*name``) a file may use.
MAX_YAML_ALIASES = 64
#: Most nodes a document may have with its aliases expanded.
MAX_YAML_NODES = 20_000
#: The tags a file may carry: YAML's standard ones (what a plain ``key: value`` resolves to).
STANDARD_TAG = "tag:yaml.org,2002:"
PLAIN_DATA = ("null", "bool", "int", "float", "str", "seq", "map", "merge", "timestamp", "binary", "set", "omap",
              "pairs", "value")

_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser where installed: fast on a large file


class _Refused(yaml.YAMLError):
    """A document over a bound: its message is the one line the user sees."""


def load_yaml(path: str | Path, what: str = "config", error: type[ConfigError] = ConfigError):
    """The document in the YAML file ``path`` (plain data only, within the bounds above); raises ``error``
    naming the file when it cannot be read (``what`` says what it was to be), is over a bound, or is not YAML."""
    path = Path(path)
    data = read_bounded(path, what, error, MAX_YAML_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read {what} (not UTF-8 text: byte {exc.start})") from None
    try:
        check_events(text)
        return yaml.load(text, Loader=_Loader)
    except _Refused as exc:
        raise error(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None) or exc
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise error(f"{path}: not valid YAML ({at}{_first_line(problem)})") from None
    except (ValueError, OverflowError) as exc:  # a scalar the constructor cannot convert: an int of 5,000 digits
        raise error(f"{path}: not valid YAML ({_first_line(exc)})") from None


def check_events(text: str) -> None:
    """Raises :class:`_Refused` at the first event of ``text`` that breaks a bound of the module docstring;
    the scan stops there, so a refused file costs no more than its first bytes over the bound."""
    open_nodes: list[tuple[str | None, int]] = []  # each open collection: its anchor, the node count before it
    expanded: dict[str, int] = {}  # anchor -> its node's size with aliases expanded
    nodes = aliases = 0
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                raise _Refused(f"{_at(event)}more than {MAX_YAML_ALIASES} aliases")
            nodes += expanded.get(event.anchor, 1)  # an unknown anchor: the loader names it
        elif isinstance(event, (yaml.ScalarEvent, yaml.CollectionStartEvent)):
            tag = event.tag
            if tag and tag != "!" and not (tag.startswith(STANDARD_TAG) and tag[len(STANDARD_TAG):] in PLAIN_DATA):
                raise _Refused(f"{_at(event)}tag {excerpt(tag)} is not plain data (only YAML's standard tags are read)")
            nodes += 1
            if isinstance(event, yaml.ScalarEvent):
                if event.anchor:
                    expanded[event.anchor] = 1
            else:
                open_nodes.append((event.anchor, nodes - 1))
                if len(open_nodes) > MAX_YAML_DEPTH:
                    raise _Refused(f"{_at(event)}nested more than {MAX_YAML_DEPTH} deep")
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, before = open_nodes.pop()
            if anchor:
                expanded[anchor] = nodes - before
        if nodes > MAX_YAML_NODES:
            raise _Refused(f"{_at(event)}more than {MAX_YAML_NODES:,} values with its aliases expanded")


def _first_line(problem: object, limit: int = 120) -> str:
    """The first line of a parser's message, cut to ``limit`` characters."""
    text = (str(problem).strip().splitlines() or [type(problem).__name__])[0]
    return text if len(text) <= limit else f"{text[: limit - 3]}..."


def _at(event: yaml.Event) -> str:
    mark = event.start_mark
    return f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
