"""The async Python API of fieldbci: what `fieldbci fly` is a thin layer on.

    import asyncio
    from fieldbci.api import Trial, load_mission, load_policy, score

    async def main() -> None:
        mission = load_mission("missions/tiny.yaml")
        policy = load_policy("expert")   # or a checkpoint such as missions/policies/bci_spiral5.pt
        async with Trial(mission, policy=policy, speed=5.0, log_path="flightlogs/tiny.mcap") as trial:
            result = await trial.run()
        print(score(result.log_path))

    asyncio.run(main())

`Trial(..., live="127.0.0.1:8765")` also streams the trial's log topics to the Foxglove app
while it flies (port 0: the OS chooses; `trial.live.url` says where): docs/live.md.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from fieldbci.controllers.fleet import ControllerTimeouts
from fieldbci.controllers.policies import ExpertPolicy, FollowerPolicy
from fieldbci.errors import FieldbciError
from fieldbci.mission.family import Family
from fieldbci.mission.loader import Mission
from fieldbci.mission.loader import load_mission as _load_mission
from fieldbci.trial.result import TrialProgress, TrialResult
from fieldbci.trial.trial import Trial, resolve_policy


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Load and validate a mission YAML (FieldbciError naming every bad field)."""
    return _load_mission(Path(path))


def generate_missions(
    family: str | os.PathLike[str] | Family, n: int, seed: int, out_dir: str | os.PathLike[str] | None = None,
) -> list[Mission]:
    """Draw `n` flyable missions from a family (a file path or a loaded `Family`) with `seed`.

    The same family and seed give the same missions (byte-identical YAML); with `out_dir`
    the YAMLs are also written there as `{family}-s{seed}-{i:03d}.yaml`. Infeasible draws are
    redrawn (logged); an infeasible family raises FamilyError (a FieldbciError).
    """
    from fieldbci.mission.family import generate, load_family, write_generated

    fam = family if isinstance(family, Family) else load_family(Path(family))
    gen = generate(fam, n, seed)
    if out_dir is not None:
        write_generated(gen, Path(out_dir))
    return list(gen.missions)


def load_policy(path: str | os.PathLike[str]) -> FollowerPolicy | ExpertPolicy:
    """A follower policy: "expert", "expert-telemetry", or a checkpoint path from `fieldbci train`."""
    return resolve_policy(path)


def score(log_path: str | os.PathLike[str] | None) -> dict[str, Any]:
    """Score one MCAP flight log (the metrics of `fieldbci score --json`)."""
    if log_path is None:
        raise FieldbciError("score: this trial was flown without a log (give Trial(..., log_path=...))")
    from fieldbci.scoring import score_log

    return dict(score_log(log_path))


def run_campaign(
    campaign_file: str | os.PathLike[str], out_dir: str | os.PathLike[str], *, workers: int | None = None,
    ray: bool | str = False, runs: int | None = None, retry_failed: bool = False, progress: bool = True,
) -> Any:
    """Fly every run of a campaign file that `out_dir` does not hold yet (resumable); see
    `fieldbci campaign run`. `ray`: True for a local Ray instance of `workers` CPUs, or a
    cluster's address. Returns a `CampaignOutcome` (counts of runs flown and failed)."""
    from fieldbci.campaign.driver import run_campaign as _run

    address = ray if isinstance(ray, str) and ray else None
    return _run(campaign_file, out_dir, workers=workers, ray=bool(ray), ray_address=address, runs=runs,
                retry_failed=retry_failed, progress=progress)


def load_results(out_dir: str | os.PathLike[str]) -> Any:
    """A campaign's results as a `pyarrow.Table`, one row per run (pandas: `.to_pandas()`,
    polars: `polars.from_arrow(t)`, DuckDB: `duckdb.sql("select * from t")`)."""
    from fieldbci.campaign.store import read_results

    return read_results(out_dir)


__all__ = [
    "ControllerTimeouts",
    "Family",
    "Mission",
    "Trial",
    "TrialProgress",
    "TrialResult",
    "generate_missions",
    "load_mission",
    "load_policy",
    "load_results",
    "run_campaign",
    "score",
]
