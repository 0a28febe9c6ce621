"""PX4 flight modes as they appear in HEARTBEAT.custom_mode: main_mode << 16 | sub_mode << 24."""

from __future__ import annotations

from enum import Enum


class FlightMode(Enum):
    """PX4 (main_mode, sub_mode) pairs; the value is the pair."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24


# Modes that need a pilot's sticks: without RC, PX4 SITL refuses them, and so does the shim.
MANUAL_MODES = frozenset(
    {FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.ACRO, FlightMode.STABILIZED}
)

_BY_PAIR = {m.value: m for m in FlightMode}


def mode_from_main_sub(main_mode: float, sub_mode: float) -> FlightMode | None:
    """The mode DO_SET_MODE asks for (param2 = main, param3 = sub), or None if unknown.

    PX4 treats AUTO with sub mode 0 as AUTO_LOITER.
    """
    try:
        main, sub = int(main_mode), int(sub_mode)
    except (ValueError, OverflowError):  # NaN or inf from a hostile client
        return None
    if main == 4 and sub == 0:
        return FlightMode.AUTO_LOITER
    if main != 4:
        sub = 0
    return _BY_PAIR.get((main, sub))


def mode_from_custom(custom_mode: int) -> FlightMode | None:
    return mode_from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
