"""User-facing errors: the CLI prints them as one clear message and exits non-zero."""

from __future__ import annotations


class FieldbciError(Exception):
    """An error caused by bad input (a file, an argument, a checkpoint), not by a bug.

    `exit_code` is what the CLI returns: 2 for bad input, as argparse does.
    """

    exit_code: int = 2

    def __init__(self, message: str, *, details: list[str] | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.details: list[str] = list(details or [])

    def __str__(self) -> str:
        if not self.details:
            return self.message
        return self.message + "\n" + "\n".join(f"  {d}" for d in self.details)
