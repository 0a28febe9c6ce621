"""fieldbci: software-in-the-loop field trials for learned drone-swarm formation control."""

from __future__ import annotations

__version__ = "0.1.0"
