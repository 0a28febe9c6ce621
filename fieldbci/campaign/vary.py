"""Dotted paths into the mission schema (`radio.extra_loss`, `path.hover_points`), applied to a
mission's YAML mapping; the result is validated again by the mission loader."""

from __future__ import annotations

import copy
import json
import types
import typing
from typing import Any

from pydantic import BaseModel

from fieldbci.mission.schema import MissionModel


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model class inside an annotation (`Burst | None` -> Burst), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        for arg in typing.get_args(annotation):
            found = _model_in(arg)
            if found is not None:
                return found
    return None


def _is_sequence(annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        return any(_is_sequence(a) for a in typing.get_args(annotation))
    return origin in (tuple, list)


def path_problem(dotted: str) -> str | None:
    """Why `dotted` names no field of the mission schema (None when it does).

    Each part must be a field of the model reached so far; a number may index a list field
    (`path.hover_points.0.hover_s`). `dict` fields (`compute.profiles`) accept any key below.
    """
    parts = dotted.split(".")
    if any(p == "" for p in parts):
        return "empty part in the dotted path"
    model: type[BaseModel] | None = MissionModel
    annotation: Any = None
    walked: list[str] = []
    for part in parts:
        if model is None:
            if annotation is not None and _is_sequence(annotation) and part.isdigit():
                item = typing.get_args(annotation)
                inner = _model_in(item[0]) if item else None
                model, annotation = inner, None
                walked.append(part)
                continue
            if annotation is not None and typing.get_origin(annotation) is dict:
                return None  # free-form mapping (profile names): the loader judges the value
            where = ".".join(walked)
            return f"{where} has no sub-field {part!r}"
        fields = model.model_fields
        if part not in fields:
            where = ".".join(walked) or "the mission"
            return f"{where} has no field {part!r} (known: {', '.join(sorted(fields))})"
        annotation = fields[part].annotation
        model = _model_in(annotation)
        walked.append(part)
    return None


def set_path(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """A deep copy of the mission mapping `data` with `dotted` set to `value` (sections that
    the file left to their defaults are created)."""
    out = copy.deepcopy(data)
    cur: Any = out
    parts = dotted.split(".")
    for part in parts[:-1]:
        if isinstance(cur, list):
            cur = cur[int(part)]
            continue
        nxt = cur.get(part)
        if not isinstance(nxt, dict | list):
            nxt = {}
            cur[part] = nxt
        cur = nxt
    last = parts[-1]
    if isinstance(cur, list):
        cur[int(last)] = copy.deepcopy(value)
    else:
        cur[last] = copy.deepcopy(value)
    return out


def canonical(value: Any) -> str:
    """A vary value as canonical JSON (the cell key and the results column)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def numeric_value(value: Any) -> float | None:
    """Where a vary value sits on a figure's x axis: a number as itself, a list by its length
    (the number of hover points), anything else has no position (None)."""
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, list | tuple):
        return float(len(value))
    return None
