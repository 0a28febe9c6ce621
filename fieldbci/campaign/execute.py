"""One campaign run: a pure function of its task (a plain dict, so it crosses process and
Ray boundaries as is). Same task, same result, whichever executor or machine runs it.

The task's keys: runner ("headless" | "sitl"), mission_yaml, mission_source, policy (a
builtin name or an absolute checkpoint path), seed, log_path, max_sim_s, speed.
The result: status, error, score (the dict of `fieldbci score --json`, or None), wall_s,
cpu_s, log_path, host.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any


def single_thread() -> None:
    """Every run is single-threaded: a worker is one core, and torch's or OpenMP's own
    threads would only fight the other workers for the same cores. Called first thing in a
    worker process, before torch is imported there."""
    os.environ["OMP_NUM_THREADS"] = "1"


def _headless(mission: Any, policy_name: str, seed: int, log_path: Path,
              max_sim_s: float | None) -> tuple[dict[str, Any], bool]:
    """Score of one headless flight, and whether the runner saw it through (landed)."""
    from fieldbci.controllers.policies import policy_algo, policy_sha256
    from fieldbci.headless.runner import run_headless
    from fieldbci.scoring import score_log
    from fieldbci.telemetry import FlightLog
    from fieldbci.trial.trial import resolve_policy

    if policy_name == "hover":
        follower: Any = "hover"
        algo, sha = "hover", ""
    else:
        pol = resolve_policy(policy_name)
        # Experts go by name: the runner's privileged ("expert") or noisy-GPS law.
        follower = policy_name if policy_name in ("expert", "expert-telemetry") else pol
        algo, sha = policy_algo(pol), policy_sha256(pol)
    partial = log_path.with_name(f".{log_path.name}.{os.getpid()}.partial")
    flog = FlightLog.create(partial, mission=mission, seed=seed, speed=0.0, source="campaign",
                            policy_algo=algo, policy_sha256=sha)
    try:
        result = run_headless(mission, follower_policy=follower, seed=seed, log=flog, max_sim_s=max_sim_s)
    finally:
        flog.close()
    os.replace(partial, log_path)  # a log under its final name is a whole one
    return dict(score_log(log_path)), bool(result.completed)


def _sitl(mission: Any, policy_name: str, seed: int, log_path: Path,
          speed: float) -> tuple[dict[str, Any], bool, float]:
    from fieldbci.trial.trial import Trial

    partial = log_path.with_name(f".{log_path.name}.{os.getpid()}.partial")

    async def fly() -> Any:
        trial = Trial(mission, policy=policy_name, speed=speed, seed=seed, log_path=partial,
                      base_port=0, allow_other_mission=True, score=False)
        async with trial:
            return await trial.run()

    result = asyncio.run(fly())
    os.replace(partial, log_path)
    from fieldbci.scoring import score_log

    ok = bool(result.completed) and not result.aborted and not result.failures
    return dict(score_log(log_path)), ok, float(result.vehicles_cpu_s)


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """Fly one run; never raises for a failure of the run itself (it is a result)."""
    t0, c0 = time.perf_counter(), time.process_time()
    log_path = Path(task["log_path"])
    score: dict[str, Any] | None = None
    extra_cpu = 0.0
    status, error = "failed", ""
    try:
        from fieldbci.learning.policy import single_thread_inference

        single_thread_inference()
        from fieldbci.mission.loader import parse_mission

        mission = parse_mission(task["mission_yaml"], source=task["mission_source"])
        log_path.parent.mkdir(parents=True, exist_ok=True)
        if task["runner"] == "sitl":
            score, flown, extra_cpu = _sitl(mission, task["policy"], int(task["seed"]), log_path,
                                            float(task["speed"]))
        else:
            score, flown = _headless(mission, task["policy"], int(task["seed"]), log_path, task.get("max_sim_s"))
        # The scorer's own verdict (`complete`, with its reasons) decides too: a run it
        # calls incomplete is never averaged in as a good one (report.py).
        if flown and score.get("completed") and not score.get("truncated") and score.get("complete", True):
            status = "ok"
        else:
            status = "incomplete"
            reasons = "; ".join(str(r.get("message", r)) for r in score.get("incomplete_reasons") or [])
            error = (reasons or "the trial did not finish (mission and landing)") + (
                f"; max_sim_s={task['max_sim_s']:g}" if task.get("max_sim_s") else "")
    except Exception as exc:  # a run's failure is a row, never a crashed campaign
        frames = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
        status, error = "failed", f"{type(exc).__name__}: {exc}{where}"
    return {
        "status": status,
        "error": error,
        "score": score,
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0 + extra_cpu,
        "log_path": str(log_path) if log_path.exists() else "",
        "host": socket.gethostname(),
    }
