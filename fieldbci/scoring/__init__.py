"""Post-flight scoring from the flight log alone: the paper's metrics, aggregates, plots."""

from __future__ import annotations

from fieldbci.scoring.aggregate import score_logs
from fieldbci.scoring.trial import score_data, score_log

__all__ = ["score_data", "score_log", "score_logs"]
