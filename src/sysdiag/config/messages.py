"""One-line config error messages: the dotted path of a pydantic error and a did-you-mean."""

from __future__ import annotations

import difflib
import types
import typing
from typing import Annotated, Any

from pydantic import BaseModel, ValidationError


def describe_validation_error(exc: ValidationError, source: str, schema: type[BaseModel]) -> str:
    """One line for the first pydantic error: the dotted path, the problem, a suggestion.

    ``schema`` is the model that was validated (the location is resolved through it).
    """
    err = exc.errors()[0]
    path, candidates = _resolve_loc(schema, list(err["loc"]))
    dotted = path or "(top level)"
    if err["type"] == "extra_forbidden":
        key = str(err["loc"][-1])
        suggestion = did_you_mean(key, candidates)
        tail = f", {suggestion}" if suggestion else ""
        if not suggestion and candidates:
            tail = f" (known keys: {', '.join(sorted(candidates))})"
        return f"{source}: {dotted}: unknown key{tail}"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "union_tag_invalid" or err["type"] == "union_tag_not_found":
        return f"{source}: {dotted}: {msg}"
    got = err.get("input")
    shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
    return f"{source}: {dotted}: {msg}{shown}"


def did_you_mean(key: str, candidates: list[str]) -> str:
    """``"did you mean 'x'?"`` for the closest candidate to ``key``, or ``""`` if none is close."""
    match = difflib.get_close_matches(key, candidates, n=1, cutoff=0.6)
    return f"did you mean '{match[0]}'?" if match else ""


def _resolve_loc(model: type, loc: list) -> tuple[str, list[str]]:
    """Walk a pydantic error location through the schema.

    Returns the user-facing dotted path (discriminator tags dropped, list indices as ``[i]``)
    and the valid keys at the point where the walk ends (for did-you-mean).
    """
    parts: list[str] = []
    tp: Any = model
    candidates: list[str] = []
    for i, item in enumerate(loc):
        tp = _unwrap(tp)
        last = i == len(loc) - 1
        if _is_model(tp):
            fields = {(f.alias or name): f for name, f in tp.model_fields.items()}
            candidates = list(fields)
            parts.append(str(item))
            if item not in fields:
                break
            tp = fields[item].annotation
            continue
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if origin is list and isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
            tp = args[0] if args else Any
            continue
        if origin is dict:
            parts.append(str(item))
            tp = args[1] if len(args) == 2 else Any
            continue
        members = _union_models(tp)
        if members and isinstance(item, str):
            tagged = [m for m in members if _tag(m) == item]
            if tagged:
                tp = tagged[0]
                continue
        if not last:
            parts.append(str(item))
    return ".".join(parts), candidates


def _unwrap(tp):
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
            continue
        if origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_models(tp) -> list[type]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [_unwrap(a) for a in typing.get_args(tp) if _is_model(_unwrap(a))]
    return []


def _tag(model: type) -> str | None:
    for key in ("type", "kind"):
        field = model.model_fields.get(key)
        if field is not None:
            args = typing.get_args(field.annotation)
            if args:
                return str(args[0])
    return None
