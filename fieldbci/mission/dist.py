"""A family field's value: fixed, a uniform range, or a choice list (docs/families.md).

    3.0                       fixed
    {min: 3.0, max: 4.0}      uniform in [3, 4] (integers: every integer from min to max)
    {min: 1e-4, max: 1e-2, log: true}   log-uniform (for powers spanning decades)
    {choice: [5, 8, 10]}      one of the values, equally likely

A bare list is never a range: `[a, b]` would be ambiguous with list-valued fields.
Each parser checks the field's bounds on every value the field can take (the fixed value,
both ends of a range, every choice), so a bad family fails when it is loaded, not at draw N.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

_RANGE_KEYS = {"min", "max", "log"}


@dataclass(frozen=True)
class Dist:
    """One field's distribution. `kind`: fixed | uniform | loguniform | int | choice."""

    kind: str
    values: tuple[Any, ...]  # fixed: (v,); uniform/loguniform/int: (lo, hi); choice: the options

    @staticmethod
    def fixed(v: Any) -> Dist:
        return Dist("fixed", (v,))

    def draw(self, rng: np.random.Generator) -> Any:
        """One value. Every kind consumes exactly one draw of `rng`, so that a family's other
        fields keep their stream when one field changes from fixed to a range."""
        u = float(rng.random())
        if self.kind == "fixed":
            return self.values[0]
        if self.kind == "choice":
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        lo, hi = self.values
        if self.kind == "int":
            return int(lo) + min(int(u * (int(hi) - int(lo) + 1)), int(hi) - int(lo))
        if self.kind == "loguniform":
            return float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))))
        return float(lo + u * (hi - lo))

    @property
    def lo(self) -> Any:
        return min(self.values) if self.kind != "fixed" else self.values[0]

    @property
    def hi(self) -> Any:
        return max(self.values) if self.kind != "fixed" else self.values[0]


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _num_check(x: Any, what: str, integer: bool, gt: float | None, ge: float | None, le: float | None) -> Any:
    if integer:
        if not isinstance(x, int) or isinstance(x, bool):
            raise ValueError(f"{what}must be an integer, got {x!r}")
    elif not _is_num(x):
        raise ValueError(f"{what}must be a number, got {x!r}")
    elif not math.isfinite(float(x)):
        raise ValueError(f"{what}must be a finite number")
    if gt is not None and not x > gt:
        raise ValueError(f"{what}must be > {gt:g}, got {x!r}")
    if ge is not None and not x >= ge:
        raise ValueError(f"{what}must be >= {ge:g}, got {x!r}")
    if le is not None and not x <= le:
        raise ValueError(f"{what}must be <= {le:g}, got {x!r}")
    return int(x) if integer else float(x)


def _choice(raw: dict[str, Any], check: Callable[[Any, str], Any]) -> Dist:
    if set(raw) != {"choice"}:
        extra = sorted(set(raw) - {"choice"})
        raise ValueError(f"{extra[0]}: unknown key beside `choice`")
    opts = raw["choice"]
    if not isinstance(opts, list):
        raise ValueError(f"choice: must be a list of values, got {type(opts).__name__}")
    if not opts:
        raise ValueError("choice: empty list (give at least one value)")
    return Dist("choice", tuple(check(v, f"choice.{i}: ") for i, v in enumerate(opts)))


def number(*, integer: bool = False, gt: float | None = None, ge: float | None = None,
           le: float | None = None) -> Callable[[Any], Dist]:
    """Parser of a numeric field with the mission schema's bounds."""

    def check(x: Any, what: str = "") -> Any:
        return _num_check(x, what, integer, gt, ge, le)

    def parse(raw: Any) -> Dist:
        if isinstance(raw, Dist):
            return raw
        if isinstance(raw, dict):
            if "choice" in raw:
                return _choice(raw, check)
            unknown = sorted(set(raw) - _RANGE_KEYS)
            if unknown:
                raise ValueError(f"{unknown[0]}: unknown key (a range has min, max and log; a choice has choice)")
            for key in ("min", "max"):
                if key not in raw:
                    raise ValueError(f"{key}: required in a range")
            lo, hi = check(raw["min"], "min: "), check(raw["max"], "max: ")
            if lo > hi:
                raise ValueError(f"min: {lo:g} is above max {hi:g}")
            log = raw.get("log", False)
            if not isinstance(log, bool):
                raise ValueError(f"log: must be true or false, got {log!r}")
            if log and integer:
                raise ValueError("log: log-uniform ranges are for real numbers only")
            if log and not lo > 0:
                raise ValueError(f"min: a log-uniform range needs min > 0, got {lo:g}")
            kind = "int" if integer else ("loguniform" if log else "uniform")
            return Dist(kind, (lo, hi))
        if isinstance(raw, list):
            raise ValueError("a list is not a range here; write a range as {min, max} or a choice as {choice}")
        return Dist.fixed(check(raw))

    return parse


def options(allowed: Sequence[Any], type_name: str) -> Callable[[Any], Dist]:
    """Parser of a field that takes one of `allowed` (fixed or `{choice: [...]}`)."""

    def check(x: Any, what: str = "") -> Any:
        if isinstance(x, bool) != isinstance(allowed[0], bool) or x not in allowed:
            raise ValueError(f"{what}must be one of {list(allowed)} ({type_name}), got {x!r}")
        return x

    def parse(raw: Any) -> Dist:
        if isinstance(raw, Dist):
            return raw
        if isinstance(raw, dict):
            if "choice" not in raw:
                raise ValueError(f"must be one of {list(allowed)} ({type_name}) or {{choice}} of them")
            return _choice(raw, check)
        return Dist.fixed(check(raw))

    return parse
