"""The computation model of the paper, eqs. (4)-(5), per vehicle and compute profile.

cycles = W bits                (the workload W in cycles/bit times the bits processed)
time   = cycles / f            (4)
energy = xi cycles f^2         (5)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def compute_cycles(bits: ArrayLike, workload_cycles_per_bit: float) -> NDArray[np.float64]:
    return np.asarray(bits, dtype=np.float64) * workload_cycles_per_bit


def compute_time_s(cycles: ArrayLike, cpu_hz: ArrayLike) -> NDArray[np.float64]:
    """Eq. (4): seconds to run `cycles` at `cpu_hz`."""
    return np.asarray(cycles, dtype=np.float64) / np.asarray(cpu_hz, dtype=np.float64)


def compute_energy_j(cycles: ArrayLike, cpu_hz: ArrayLike, xi: float) -> NDArray[np.float64]:
    """Eq. (5): xi * cycles * f^2 (J); grows with the square of the clock frequency."""
    f = np.asarray(cpu_hz, dtype=np.float64)
    return xi * np.asarray(cycles, dtype=np.float64) * f * f
