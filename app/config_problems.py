"""Configuration problems in the words of the file: one line each, all of them at once.

pydantic reports where a value failed as a path of field names and list indices
(``sensors.0.address``) and the value as Python sees it (``153``). A user reads the TOML
file instead: a sensor is the ``[[sensors]]`` table with ``id = "right"``, and an I2C address
is ``0x99``. This module turns each of pydantic's errors into that form and, for an unknown
key, suggests the setting it was probably meant to be. It knows no setting by name: the
models are walked generically, so sections other modules add (``[[zones]]``, ``[mqtt]``,
``[history]``) get the same treatment.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel
from pydantic_core import ErrorDetails

Loc = Sequence[int | str]

INIT_HINT = "'tof-tracker config init' writes an example file with every setting explained"


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The models an annotation holds: ``M``, ``M | None``, ``list[M]``, ``dict[str, M]``."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _models_in(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType, list, tuple, set, frozenset, dict,
                  Sequence, Mapping):
        args = typing.get_args(annotation)
        if origin in (dict, Mapping) and args:
            args = args[1:]
        return [m for arg in args for m in _models_in(arg)]
    return []


def _holds_dict(annotation: Any) -> bool:
    """True for ``dict[...]`` (or a union with one): the next path part is a dict key."""
    origin = typing.get_origin(annotation)
    if origin in (dict, Mapping):
        return True
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        return any(_holds_dict(arg) for arg in typing.get_args(annotation))
    return False


def model_at(model: type[BaseModel], loc: Loc) -> type[BaseModel] | None:
    """The model whose fields live at ``loc`` (e.g. ``("sensors", 0)`` -> SensorConfig)."""
    current: type[BaseModel] | None = model
    dict_key_next = False
    for part in loc:
        if isinstance(part, int):
            continue  # a list item: same model as the list's items
        if dict_key_next:
            dict_key_next = False
            continue
        field = current.model_fields.get(part) if current is not None else None
        if field is None:
            return None
        found = _models_in(field.annotation)
        dict_key_next = _holds_dict(field.annotation)
        current = found[0] if found else None
    return current


def setting_names(model: type[BaseModel]) -> list[str]:
    """The keys a file may use for ``model`` (field names and their aliases)."""
    names = []
    for name, field in model.model_fields.items():
        names.append(name)
        if isinstance(field.alias, str) and field.alias != name:
            names.append(field.alias)
    return names


def did_you_mean(key: str, candidates: Sequence[str]) -> str | None:
    """The candidate ``key`` is most likely a misspelling of, if one is close enough."""
    lowered = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(key.lower(), list(lowered), n=1, cutoff=0.6)
    return lowered[close[0]] if close else None


def place(loc: Loc, data: Any) -> str:
    """``sensors[right].address``: list items by their ``id`` (else ``#n``, from 1)."""
    text = ""
    node = data
    for part in loc:
        if isinstance(part, int):
            item = node[part] if isinstance(node, list) and -len(node) <= part < len(node) \
                else None
            ident = item.get("id") if isinstance(item, Mapping) else None
            label = ident if isinstance(ident, str) and ident.strip() else f"#{part + 1}"
            text += f"[{label}]"
            node = item
        else:
            text += f".{part}" if text else str(part)
            node = node.get(part) if isinstance(node, Mapping) else None
    return text


def is_address(key: int | str | None) -> bool:
    return isinstance(key, str) and (key == "address" or key.endswith("_address"))


def show_value(key: int | str | None, value: Any) -> str:
    """How the file would write ``value``: I2C addresses in hex, strings quoted."""
    if is_address(key) and not isinstance(value, bool):
        try:
            number = value if isinstance(value, int) else int(str(value), 0)
        except ValueError:
            return repr(value)
        return f"0x{number:02x}" if number >= 0 else str(number)
    return repr(value)


def _reason(err: ErrorDetails) -> str:
    """pydantic's message, phrased as what the value must be."""
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "missing":
        return "is required"
    return msg.replace("Input should be", "must be", 1)


def describe(err: ErrorDetails, data: Any, model: type[BaseModel],
             sources: Mapping[str, str]) -> list[str]:
    """One line per problem in ``err`` (a model-level check may report several)."""
    loc = tuple(err["loc"])
    origin = None if not loc else (  # a table's key ([mqtt] host) has its own source
        sources.get(".".join(str(p) for p in loc[:2])) or sources.get(str(loc[0])))
    where = f" (from {origin})" if origin and origin != "default" else ""
    if not loc:  # model-level checks name their fields themselves, one problem a line
        return [line + where for line in _reason(err).splitlines() if line.strip()]
    name = place(loc, data)
    key = loc[-1]
    if err["type"] == "extra_forbidden":
        parent = model_at(model, loc[:-1])
        guess = did_you_mean(str(key), setting_names(parent)) if parent else None
        if guess is not None:
            hint = f"did you mean {guess}?"
        elif parent is not None:
            hint = "the settings here are " + ", ".join(setting_names(parent))
        else:
            hint = INIT_HINT
        return [f"{name}: unknown setting{where}; {hint}"]
    if err["type"] == "missing":
        return [f"{name}: is required{where}"]
    value = err.get("input")
    shown = "" if isinstance(value, dict | list) else f" = {show_value(key, value)}"
    return [f"{name}{shown}: {_reason(err)}{where}"]


def readable_problems(errors: Sequence[ErrorDetails], data: Any, model: type[BaseModel],
                      sources: Mapping[str, str]) -> list[str]:
    """Every error of one validation, each as a line the user can act on."""
    return [line for err in errors for line in describe(err, data, model, sources)]
