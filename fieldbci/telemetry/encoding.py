"""JSON encoding of log messages: numpy values to plain lists, non-finite floats to null."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def vec(x: Any) -> list[float] | None:
    if x is None:
        return None
    return np.asarray(x, dtype=np.float64).reshape(-1).tolist()  # type: ignore[no-any-return]


def num(x: Any) -> float | None:
    if x is None:
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def sanitize(obj: Any) -> Any:
    """Non-finite floats become null (JSON has no NaN/inf; Foxglove rejects them)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: sanitize(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [sanitize(v) for v in obj]
    if isinstance(obj, np.generic):
        return sanitize(obj.item())
    if isinstance(obj, np.ndarray):
        return sanitize(obj.tolist())
    return obj


# One encoder for every message: json.dumps with arguments builds a new one per call.
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def encode(msg: Mapping[str, Any]) -> bytes:
    try:
        return _ENCODER.encode(msg).encode()
    except (ValueError, TypeError):
        return _ENCODER.encode(sanitize(msg)).encode()
