"""Learning: the formation POMDP, expert demonstrations, actors, checkpoints, BC and the
training driver (BCI, MAGAIL, ILPO and TRPO live beside them in `algos/` and `trpo.py`)."""

from __future__ import annotations
