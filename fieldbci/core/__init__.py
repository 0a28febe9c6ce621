"""Units, frames, rates and frozen state records (the sim-time clock controllers wait on is `controllers.clock`)."""

from __future__ import annotations
