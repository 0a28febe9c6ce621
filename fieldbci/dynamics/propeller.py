"""The F450's propeller tables (thrust and power coefficients over advance ratio).

Read at run time from the `jsbsim` wheel's `engine/DJI_9450.xml`, the file JSBSim itself
flies, so the surrogate and JSBSim can never disagree about the propeller.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim
import numpy as np
from numpy.typing import NDArray

PROPELLER_FILE = Path(jsbsim.get_default_root_dir()) / "engine" / "DJI_9450.xml"


@functools.cache
def propeller_tables() -> dict[str, NDArray[np.float64]]:
    """{'J', 'C_THRUST', 'C_POWER'}: advance ratios and the two coefficients on one grid."""
    root = ET.parse(PROPELLER_FILE).getroot()  # the wheel's own file, not user input
    tables: dict[str, NDArray[np.float64]] = {}
    for t in root.iter("table"):
        data = t.find("tableData")
        if data is None or data.text is None:
            continue
        arr = np.array([[float(x) for x in line.split()] for line in data.text.strip().splitlines()])
        tables[str(t.get("name"))] = arr
    ct, cp = tables["C_THRUST"], tables["C_POWER"]
    j = ct[:, 0]
    return {"J": j, "C_THRUST": ct[:, 1], "C_POWER": np.interp(j, cp[:, 0], cp[:, 1])}
