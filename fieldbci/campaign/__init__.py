"""Campaigns: grids of missions x policies x mission settings x seeds, flown as independent
headless (or SITL) runs on a local process pool or on Ray, results in one Parquet table.

    spec.py      the campaign file (YAML) and its validation, with field paths
    vary.py      dotted paths into the mission schema, applied to a mission's YAML
    cells.py     the grid expanded into cells and runs (run k of a cell uses seed + k)
    execute.py   one run, a pure function of its task (what a worker or a Ray task calls)
    store.py     the results dataset: one atomically written Parquet part per finished run
    executors.py the local spawn pool and the Ray executor, both with per-run timeouts
    driver.py    run_campaign: plan, skip what is written, fly the rest, write as they finish
    report.py    status per cell, figures against each varied parameter, the summary table
"""

from __future__ import annotations
