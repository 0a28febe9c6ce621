"""Headless and SITL fly the same takeoff and assembly: the targets the headless runner
commands (read back from its MCAP log) are, per vehicle, the targets of the plan that the
SITL controllers fly (`fieldbci.mission.assembly.assembly_plan`, handed to every
`flight.assemble`): layer altitude (the takeoff altitude SITL sets), transit point, slot.

Here on missions drawn from the families with seeds nobody tuned the plan on; the same check
runs on flights other modules fly anyway (one flight each, for the suite's time): spiral_5 on
tests/scoring/test_sim_flight.py's expert flight, spiral_8 on
tests/learning/test_shipped_policies.py's flight, and tiny in tests/telemetry/test_live.py,
where the SITL side (the live trial's log) is compared with the headless one too."""

from __future__ import annotations

from pathlib import Path

import pytest
from assembly_helpers import check_headless_flies_plan, check_plan_differs_per_vehicle, headless_log

from fieldbci.api import generate_missions
from fieldbci.mission import Mission
from fieldbci.mission.assembly import assembly_plan

REPO = Path(__file__).resolve().parents[2]
FAMILIES = REPO / "missions" / "families"

# Seeds never used elsewhere: missions nobody tuned the plan on.
MISSIONS: list[Mission] = (generate_missions(FAMILIES / "spiral_5.yaml", 1, 1313)
                           + generate_missions(FAMILIES / "spiral_8.yaml", 1, 1314))


@pytest.mark.parametrize("mission", MISSIONS, ids=[m.name for m in MISSIONS])
def test_headless_takeoff_and_assembly_targets_are_the_sitl_plan(mission: Mission, tmp_path: Path) -> None:
    data = headless_log(mission, tmp_path / "headless.mcap")
    plan = assembly_plan(mission)
    check_headless_flies_plan(data, plan)
    check_plan_differs_per_vehicle(mission, plan)
