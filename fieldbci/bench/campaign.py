"""Campaign throughput: headless whole-mission runs per hour per core, 1 -> 2 worker scaling, Ray overhead.

Each figure comes from a real campaign (`fieldbci.campaign`, temporary directory) of the
BCI checkpoint of each swarm size on its shipped mission:
- runs per hour per core on spiral_5 and spiral_8: one local worker, from the campaign's
  wall time (and, steadier on a shared machine, from each run's CPU time);
- scaling efficiency from 1 to 2 workers on spiral_5: (rate with 2) / (2 x rate with 1);
- Ray against the local pool on spiral_5 with 2 workers: the per-run overhead
  (campaign wall difference, start-up excluded, over the runs) as a share of a run.
Figures taken while other jobs share the machine are noisy: say so when reporting them.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from fieldbci.errors import FieldbciError

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=int, default=4, help="runs per configuration (default 4; even, >= 2)")
    p.add_argument("--policy", default="bci", help="checkpoint family in missions/policies (default bci) or expert")
    p.add_argument("--no-ray", action="store_true", help="skip the Ray comparison")
    p.add_argument("--keep", metavar="DIR", help="keep the campaign directories in DIR")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def _campaign(path: Path, name: str, mission: str, policy: str, runs: int) -> Path:
    path.write_text(f"name: {name}\nruns: {runs}\nseed: 0\ntimeout_s: 3600\n"
                    f"grid:\n  mission: [{mission}]\n  policy: [{policy}]\n")
    return path


def _fly(campaign: Path, out: Path, *, workers: int, ray: bool) -> dict[str, Any]:
    from fieldbci.campaign.driver import run_campaign
    from fieldbci.campaign.store import read_results

    with open(os.devnull, "w") as quiet:
        t0 = time.perf_counter()
        outcome = run_campaign(campaign, out, workers=workers, ray=ray, progress=False, stream=quiet)
        wall = time.perf_counter() - t0
    rows = read_results(out).to_pylist()
    if outcome.failed or any(r["status"] != "ok" for r in rows):
        raise FieldbciError(f"bench campaign {campaign.name}: runs failed: "
                            + "; ".join(str(r["error"]) for r in rows if r["status"] != "ok"))
    run_wall = [float(r["wall_s"]) for r in rows]
    run_cpu = [float(r["cpu_s"]) for r in rows]
    return {
        "runs": len(rows), "workers": workers, "executor": "ray" if ray else "local", "campaign_wall_s": wall,
        "run_wall_s_mean": sum(run_wall) / len(run_wall), "run_cpu_s_mean": sum(run_cpu) / len(run_cpu),
        "runs_per_hour": len(rows) / wall * 3600.0,
        "runs_per_hour_per_core": len(rows) / wall * 3600.0 / workers,
        "runs_per_cpu_hour": 3600.0 / (sum(run_cpu) / len(run_cpu)),
        "sim_s": [r["duration_s"] for r in rows],
    }


def _startup_s(workers: int, ray: bool) -> float:
    """Time to bring an executor up and down with nothing to fly (spawned workers import the
    stack; Ray starts its local instance)."""
    from fieldbci.campaign.executors import LocalPool, RayExecutor

    t0 = time.perf_counter()
    ex: Any = RayExecutor(None, workers, 60.0) if ray else LocalPool(workers, 60.0)
    if ray:
        import ray as ray_mod

        # As `RayExecutor.run` with work to do: the local instance and its warmed workers.
        ex.init_local(workers)
        try:
            ex.warm_up(workers)
        finally:
            ray_mod.shutdown()
    else:
        # The pool spawns only for work; an empty campaign costs nothing, so time the spawn.
        import multiprocessing as mp

        from fieldbci.campaign.executors import _Worker

        pool = [_Worker(mp.get_context("spawn")) for _ in range(workers)]
        for w in pool:
            w.conn.send(None)
            w.proc.join()
    return time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    if args.runs < 2 or args.runs % 2:
        raise FieldbciError(f"--runs must be even and >= 2, got {args.runs}")
    tmp = tempfile.TemporaryDirectory(prefix="bench-campaign-") if not args.keep else None
    root = Path(args.keep) if args.keep else Path(tmp.name)  # type: ignore[union-attr]
    root.mkdir(parents=True, exist_ok=True)

    def policy(n: int) -> str:
        return args.policy if args.policy.startswith("expert") else str(REPO / "missions" / "policies" / f"{args.policy}_spiral{n}.pt")

    out: dict[str, Any] = {"cores": os.cpu_count(), "load_avg_1min_start": os.getloadavg()[0]}
    for n in (5, 8):
        c = _campaign(root / f"s{n}.yaml", f"bench-s{n}", str(REPO / "missions" / f"spiral_{n}.yaml"), policy(n),
                      args.runs if n == 5 else args.runs // 2)
        out[f"spiral_{n}_workers1"] = _fly(c, root / f"s{n}-w1", workers=1, ray=False)
    c5 = root / "s5.yaml"
    out["spiral_5_workers2"] = two = _fly(c5, root / "s5-w2", workers=2, ray=False)
    one = out["spiral_5_workers1"]
    out["scaling_efficiency_1_to_2"] = two["runs_per_hour"] / (2.0 * one["runs_per_hour"])
    # The CPU a run needs alone / with a neighbour: what the wall-clock efficiency would be on
    # two otherwise idle cores (memory and cache contention included, the other jobs not).
    out["scaling_efficiency_1_to_2_cpu"] = one["run_cpu_s_mean"] / two["run_cpu_s_mean"]
    out["startup_local_2_s"] = _startup_s(2, ray=False)
    if not args.no_ray:
        out["spiral_5_ray2"] = ray = _fly(c5, root / "s5-ray2", workers=2, ray=True)
        out["startup_ray_2_s"] = _startup_s(2, ray=True)
        # Start-up apart: what each run costs more through Ray than through the pool.
        extra = ((ray["campaign_wall_s"] - out["startup_ray_2_s"]) - (two["campaign_wall_s"] - out["startup_local_2_s"]))
        out["ray_overhead_per_run_s"] = extra / ray["runs"] * 2  # 2 runs fly at once
        out["ray_overhead_share_of_run"] = out["ray_overhead_per_run_s"] / two["run_wall_s_mean"]
        out["ray_run_wall_vs_local"] = ray["run_wall_s_mean"] / two["run_wall_s_mean"] - 1.0
        out["ray_run_cpu_vs_local"] = ray["run_cpu_s_mean"] / two["run_cpu_s_mean"] - 1.0
    out["load_avg_1min_end"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        _print(out)
    if tmp is not None:
        tmp.cleanup()
    return 0


def _print(out: dict[str, Any]) -> None:
    print(f"machine: {out['cores']} cores, load average {out['load_avg_1min_start']:.1f} -> {out['load_avg_1min_end']:.1f}"
          " (figures are noisy on a shared machine)")
    for key in ("spiral_5_workers1", "spiral_8_workers1", "spiral_5_workers2", "spiral_5_ray2"):
        r = out.get(key)
        if r is None:
            continue
        print(f"{key:18s} {r['runs']} runs in {r['campaign_wall_s']:7.1f} s: {r['runs_per_hour_per_core']:6.1f} runs/h/core "
              f"(wall), {r['runs_per_cpu_hour']:6.1f} runs per CPU-hour; a run {r['run_wall_s_mean']:.1f} s wall, "
              f"{r['run_cpu_s_mean']:.1f} s CPU, {sum(r['sim_s']) / len(r['sim_s']):.0f} s sim")
    print(f"scaling efficiency 1 -> 2 workers (spiral_5): {100 * out['scaling_efficiency_1_to_2']:.1f} % by wall clock "
          f"(aim >= 90 %), {100 * out['scaling_efficiency_1_to_2_cpu']:.1f} % by CPU per run")
    print(f"start-up: local pool of 2 {out['startup_local_2_s']:.1f} s" + (
        f", Ray local instance of 2 {out['startup_ray_2_s']:.1f} s" if "startup_ray_2_s" in out else ""))
    if "ray_overhead_per_run_s" in out:
        print(f"Ray overhead per run: {out['ray_overhead_per_run_s']:.2f} s = {100 * out['ray_overhead_share_of_run']:.1f} % "
              f"of a run (aim < 5 %); a run's own wall time through Ray {100 * out['ray_run_wall_vs_local']:+.1f} %, "
              f"its CPU time {100 * out['ray_run_cpu_vs_local']:+.1f} %")
