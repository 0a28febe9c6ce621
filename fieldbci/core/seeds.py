"""One run seed, one world: the streams a flight draws from, the same in both runners.

The headless runner and the SITL stack (vehicles' process and trial) draw the radio's fading,
the vehicles' navigation errors, the world's gusts and the raw GPS fixes from these streams,
so a run of seed S meets the same wind and the same GPS error process whichever way it is
flown, and a headless-against-SITL comparison of one seed measures the stack, not two draws
of the noise (issue 11: before, the two sides of one seed drew independent noise, and the
slot errors of a mission differed by -14 % to +22 % for that alone).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RunSeeds:
    radio: np.random.SeedSequence
    sensor: np.random.SeedSequence  # the navigation error model (fieldbci.dynamics.sensors)
    world: int  # JSBSim swarm: gusts
    fix: np.random.SeedSequence  # raw GPS fixes


def run_seeds(seed: int) -> RunSeeds:
    """The streams of run seed `seed` (children of `SeedSequence(seed)`, in this order)."""
    radio, sensor, world, fix = np.random.SeedSequence(seed).spawn(4)
    return RunSeeds(radio=radio, sensor=sensor, world=int(world.generate_state(1)[0]), fix=fix)
