"""Communication (paper eqs. 6-9) and computation (eqs. 4-5) models: pure, vectorised, seeded."""

from __future__ import annotations
