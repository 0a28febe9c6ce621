"""Communication (paper eqs. 6-9, `link`; the one channel with extra loss, bursts and delay that
every caller sends through, `channel`; message objects over it, `broadcast`) and computation
(eqs. 4-5, `compute`) models: vectorised, seeded. docs/radio.md has every knob."""

from __future__ import annotations
