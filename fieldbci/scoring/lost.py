"""Followers lost: a follower whose slot error stays above a threshold for a while."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.units import s_to_ns

if TYPE_CHECKING:
    from fieldbci.scoring.trial import TrialSeries

LOST_ERROR_M = 5.0
LOST_DURATION_S = 5.0


def followers_lost(
    t_ns: NDArray[np.int64], error_m: NDArray[np.float64], t0_ns: int | None, t1_ns: int | None, *,
    threshold_m: float = LOST_ERROR_M, duration_s: float = LOST_DURATION_S,
) -> list[int]:
    """Indices (0-based follower index) of followers whose slot error exceeded `threshold_m`
    for at least `duration_s` without a break, within [t0_ns, t1_ns].

    t_ns (T,) sorted sample times; error_m (T, N). A missing sample (NaN) counts as above the
    threshold: a follower that vanished from the log is lost. No window (t0 None): nobody
    can be judged, and the caller reports the run as not completed.
    """
    if t0_ns is None or len(t_ns) == 0:
        return []
    t1 = int(t_ns[-1]) if t1_ns is None else t1_ns
    sel = (t_ns >= t0_ns) & (t_ns <= t1)
    t, err = t_ns[sel], error_m[sel]
    lost: list[int] = []
    need_ns = s_to_ns(duration_s)
    for i in range(err.shape[1]):
        above = ~(err[:, i] <= threshold_m)  # NaN -> above
        start: int | None = None
        for k in range(len(t)):
            if above[k]:
                if start is None:
                    start = int(t[k])
                if int(t[k]) - start >= need_ns:
                    lost.append(i)
                    break
            else:
                start = None
    return lost


def followers_lost_in_flight(series: TrialSeries) -> list[int]:
    """`followers_lost` over a scored flight's mission window (cruise start to the end of the
    last hover), the window `fieldbci sim`, `fieldbci eval` and the learning bench judge."""
    times = series.mission_times
    return followers_lost(series.t_ns, series.error_m, times.cruise_start_ns, times.end_ns)
