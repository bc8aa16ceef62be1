"""The schema library of every YAML file pacp reads (training configs, scenarios): pydantic v2, and its errors
as one line.

A config section is a pydantic model with ``model_config = STRICT``: unknown keys are refused, nothing is
converted that YAML did not already type (an integer is never read from ``2.5``, ``true`` or ``"2"``; a
number may be an integer), and numbers are finite. Each field states its admissible range with ``Field``
(``gt``, ``ge``, ``le``, ``multiple_of``) and may carry its unit, ``Field(json_schema_extra={"unit": ...})``,
and a description, which the messages quote.

:func:`validate` builds a model and turns a :class:`pydantic.ValidationError` into the project's
:class:`~pacp_codec.errors.ConfigError` (or a subclass), whose text is :func:`describe`'s: the key's dotted
path and what is wrong with it, quoting at most a short excerpt of a bad value
(:func:`pacp_codec.untrusted.excerpt`), e.g.
``channel.tx_power_mW = -1 mW: must be > 0``, ``optim.lr must be a number, got 'fast'``,
``channel.tx_power_mW is missing (unit: mW; P_t)``, ``channel: unknown key(s) tx_power_W (known: ...)``.
A validator's own ``ValueError`` text names its key relative to where it stands: a field validator's
("must be a [min, max] pair"), a model validator's from one of the model's fields ("warmup_steps must be
...", printed ``optim.warmup_steps must be ...``).
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, TypeVar

from pydantic import AllowInfNan, BaseModel, ConfigDict, Strict, ValidationError

from .errors import ConfigError
from .untrusted import excerpt, key_names

#: Every config section's pydantic settings: unknown keys refused, no conversion, finite numbers.
STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)
#: A finite number (an integer is accepted and becomes a float); a whole number; text; true or false.
Real = Annotated[float, Strict(), AllowInfNan(False)]
Whole = Annotated[int, Strict()]
M = TypeVar("M", bound=BaseModel)


def _inner(annotation):
    """The model or item type an annotation holds: ``X | None`` -> X, ``Annotated[X, ...]`` -> X."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
        else:
            return annotation


def _walk(model: type[BaseModel] | None, loc: tuple) -> tuple[type[BaseModel] | None, object]:
    """The model that ``loc`` names inside ``model`` (None: not a model) and the field it ends at (or None)."""
    node, field = model, None
    for part in loc:
        if isinstance(part, str) and isinstance(node, type) and issubclass(node, BaseModel) and part in node.model_fields:
            field = node.model_fields[part]
            node = _inner(field.annotation)
        elif isinstance(part, int) and typing.get_origin(node) in (list, tuple):
            node = _inner(typing.get_args(node)[0])  # an item: the field's unit and description still apply
        else:
            return None, None
    return (node if isinstance(node, type) and issubclass(node, BaseModel) else None), field


def _path(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{key_names([part])}" if out else key_names([part]))
    return out


_OPS = {"greater_than": (">", "gt"), "greater_than_equal": ("≥", "ge"), "less_than": ("<", "lt"),
        "less_than_equal": ("≤", "le")}
_KINDS = {"int_type": "an integer", "int_parsing": "an integer", "int_from_float": "an integer",
          "float_type": "a number", "float_parsing": "a number", "finite_number": "finite",
          "bool_type": "true or false", "bool_parsing": "true or false", "string_type": "a string",
          "list_type": "a list", "tuple_type": "a list", "dict_type": "a mapping of keys to values",
          "model_type": "a mapping of keys to values", "model_attributes_type": "a mapping of keys to values"}


def _unknown(errors: list[dict], model: type[BaseModel] | None, root: str) -> str:
    parent = errors[0]["loc"][:-1]
    keys = [e["loc"][-1] for e in errors if e["loc"][:-1] == parent]
    node, _ = _walk(model, parent)
    known = f" (known: {', '.join(node.model_fields)})" if node is not None else ""
    where = f"{_path(parent)}: " if parent else ""
    return f"{where}unknown {'key' if parent else root}(s) {key_names(keys)}{known}"


def describe(exc: ValidationError, model: type[BaseModel] | None = None, root: str = "key") -> str:
    """One line for the first thing wrong in ``exc`` (every unknown key of one mapping at once); ``model``, the
    model validated, supplies the known keys, units and descriptions; ``root`` names the top level's keys."""
    errors = exc.errors(include_url=False)
    extra = [e for e in errors if e["type"] == "extra_forbidden"]
    if extra:
        return _unknown(extra, model, root)
    e = errors[0]
    kind, loc, value, ctx = e["type"], tuple(e["loc"]), e.get("input"), e.get("ctx") or {}
    where = _path(loc)
    node, field = _walk(model, loc)
    extra_info = (field.json_schema_extra or {}) if field is not None and isinstance(field.json_schema_extra, dict) else {}
    unit, doc = extra_info.get("unit", ""), (field.description or "") if field is not None else ""
    if kind in ("value_error", "assertion_error"):
        text = str(ctx.get("error", e["msg"]))
        return text if not loc else f"{where}.{text}" if node is not None else f"{where} {text}"
    if kind == "missing":
        detail = f" (unit: {unit}{'; ' + doc if doc else ''})" if unit else (f" ({doc})" if doc else "")
        return f"{where} is missing{detail}"
    if kind in _OPS or kind == "multiple_of":
        op, key = _OPS.get(kind, ("a multiple of", "multiple_of"))
        return f"{where} = {value:g}{' ' + unit if unit else ''}: must be {op} {ctx[key]:g}"
    if kind == "literal_error":
        return f"{where} must be {ctx['expected']}, got {excerpt(value)}"
    if kind in ("string_too_short", "too_short") and ctx.get("min_length") == 1:
        return f"{where} must not be empty"
    if kind in _KINDS:
        return f"{where + ' ' if where else ''}must be {_KINDS[kind]}, got {excerpt(value)}"
    return f"{where + ': ' if where else ''}{e['msg']}"


def validate(model: type[M], data, where: str = "", error: type[ConfigError] = ConfigError, root: str = "key",
             context: dict | None = None) -> M:
    """``model`` built from ``data``; raises ``error`` (``where: `` + :func:`describe`) when it does not fit."""
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        raise error(f"{where}: {describe(exc, model, root)}" if where else describe(exc, model, root)) from None
