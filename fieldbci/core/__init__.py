"""Units, frames, frozen state records and the simulation clock."""

from __future__ import annotations
