"""The one place pacp parses YAML: :func:`load_yaml`, for training configs and scenarios alike."""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import ConfigError


def load_yaml(path: str | Path, what: str = "config", error: type[ConfigError] = ConfigError):
    """The document in the YAML file ``path`` (safe loader: plain data only); raises ``error`` naming the file
    when it cannot be read (``what`` says what it was to be) or is not YAML."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read {what} ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None) or exc
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise error(f"{path}: not valid YAML ({at}{problem})") from None
