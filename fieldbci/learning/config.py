"""One configuration mechanism for every learner: frozen, strict pydantic models.

Every algorithm's config (`BCConfig`, `BciConfig`, `MagailConfig`, `IlpoConfig`, and the TRPO
step's `TrpoConfig` nested in the adversarial ones as `trpo`) derives from `LearnerConfig`:

* unknown keys are rejected (at any depth, e.g. `trpo.max_kll`), naming the known ones;
* wrong types are rejected, not coerced: `"3"` is not a number and `true` is not an integer
  (an integer is accepted where a number is expected, as JSON writes `1` for `1.0`);
* range checks live in the models' validators.

`parse_config(cls, overrides)` turns any of these into one `FieldbciError` whose details name
each bad field by its path (`trpo.max_kl: ...`); the CLI prints it and exits 2.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from fieldbci.errors import FieldbciError

C = TypeVar("C", bound="LearnerConfig")


class LearnerConfig(BaseModel):
    """Base of every learner's configuration (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


def _known_at(cls: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the (nested) model at `loc` (the path of an unknown key, minus the key)."""
    model: Any = cls
    for part in loc:
        field = getattr(model, "model_fields", {}).get(part)
        ann = getattr(field, "annotation", None)
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return sorted(getattr(model, "model_fields", {}))


def parse_config(cls: type[C], overrides: Mapping[str, Any] | None, *, name: str | None = None) -> C:
    """``cls`` validated from ``overrides``; every problem in one `FieldbciError` (field paths)."""
    label = name or cls.__name__
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, Mapping):
        raise FieldbciError(f"{label}: the config must be a JSON object, got {type(overrides).__name__}")
    try:
        return cls.model_validate(dict(overrides))
    except ValidationError as exc:
        details = []
        for err in exc.errors():
            loc = tuple(err["loc"])
            path = ".".join(str(p) for p in loc) or "(config)"
            if err["type"] == "extra_forbidden":
                known = _known_at(cls, loc[:-1])
                details.append(f"{path}: unknown key (known: {', '.join(known)})")
            else:
                msg = str(err["msg"]).removeprefix("Value error, ")
                # A model-level check names its field first ("max_kl must be ..."): put that
                # field on the path, so every message reads `trpo.max_kl: ...`.
                first = msg.split(" ", 1)[0]
                if first in _known_at(cls, loc):
                    path = ".".join([*(str(p) for p in loc), first])
                value = err.get("input")
                details.append(f"{path}: {msg}" if isinstance(value, dict) else f"{path}: {msg} (got {value!r})")
        raise FieldbciError(f"{label}: bad config", details=details) from None
