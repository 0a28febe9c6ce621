"""What went wrong in a trial, said in one line: the VehicleFailure inside an exception
(group) and a description of an exception that may carry no message."""

from __future__ import annotations

import traceback
from pathlib import Path

from fieldbci.controllers.flight import VehicleFailure


def vehicle_failure_in(exc: BaseException) -> VehicleFailure | None:
    """The VehicleFailure in `exc`, also from inside a controller's own TaskGroup."""
    if isinstance(exc, VehicleFailure):
        return exc
    if isinstance(exc, BaseExceptionGroup):
        for e in exc.exceptions:
            found = vehicle_failure_in(e)
            if found is not None:
                return found
    return None


def describe_exception(exc: BaseException) -> str:
    if isinstance(exc, BaseExceptionGroup):
        return "; ".join(describe_exception(e) for e in exc.exceptions)
    if str(exc):
        return f"{type(exc).__name__}: {exc}"
    # No message (a bare asyncio timeout): say where it was raised instead of "TimeoutError: ".
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "fieldbci" in f.filename] or [f for f in frames if "asyncio" not in f.filename]
    if not ours:
        return f"{type(exc).__name__} (no message)"
    f = ours[-1]
    return f"{type(exc).__name__} (no message) in {f.name}, {Path(f.filename).name}:{f.lineno}"
