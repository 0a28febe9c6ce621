"""Learning: env follower-steps/s, point-mass gap to JSBSim, policy latency, algorithm comparison.

Sections (`--sections`, comma separated):
- `env`: follower-steps per second of the formation POMDP with the expert acting, at the
  given batch sizes (`--env-batch`), for each mission;
- `gap`: the env's point-mass velocity model against JSBSim's F450 under the project's
  flight controller, on one velocity-command profile (steps, climb, descent, a 0.3 rad/s
  turn, stop): RMS and max velocity error, and the open-loop position drift;
- `policy`: `LearnedPolicy.act` latency for 8 followers on one thread, MLP and belief actors;
- `compare`: for each mission, every algorithm trained on the same budget, demonstrations and
  seeds, then flown headless on JSBSim (`--runs` runs per algorithm, spread over the seeds,
  the same run seeds for every algorithm) and scored from the MCAP logs: normalized reward,
  position error, completion time, energy with 95% CIs, and training wall time;
- `robustness`, `generalisation`, `ablation`: given policies (`--policies NAME=PATH,...`)
  flown through the campaign runner on missions of a family, against link quality, on
  unseen missions, and paired against a reference (`fieldbci.bench.learning_eval`).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from fieldbci.bench import learning_eval
from fieldbci.bench.learning_eval import EVAL_SECTIONS
from fieldbci.errors import FieldbciError
from fieldbci.learning.env import EnvConfig, FormationEnv, point_mass_step
from fieldbci.mission import Mission, load_mission

REPO_MISSIONS = Path(__file__).resolve().parents[2] / "missions"
SECTIONS = ("env", "gap", "policy", "compare", *EVAL_SECTIONS)
COMPARE_KEYS = ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_cruise_m",
                "completion_time_s", "energy_j.comp_comm")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sections", default="env,gap,policy", help=f"comma list of {','.join(SECTIONS)}")
    p.add_argument("--missions", default=f"{REPO_MISSIONS / 'spiral_5.yaml'},{REPO_MISSIONS / 'spiral_8.yaml'}",
                   help="comma list of mission files")
    p.add_argument("--env-batch", default="64,1024,4096", help="env batch sizes for the env section")
    p.add_argument("--algos", default="bci,magail,ilpo,bc,bc_rnn", help="algorithms to compare")
    p.add_argument("--seeds", default="0,1", help="training seeds")
    p.add_argument("--steps", type=int, default=200_000, help="env-step budget of every algorithm")
    p.add_argument("--runs", type=int, default=None,
                   help="JSBSim runs per algorithm and mission (compare, default 20) or per point (robustness, "
                        "generalisation, ablation: default 10, spread over the missions)")
    p.add_argument("--demo-episodes", type=int, default=50)
    p.add_argument("--demo-noise", type=float, default=0.0, help="DART noise (m/s) when recording demos")
    p.add_argument("--envs", type=int, default=EnvConfig.n_envs, help="training envs")
    p.add_argument("--horizon", type=int, default=EnvConfig.horizon_steps)
    p.add_argument("--extra-loss", type=float, default=0.0,
                   help="extra independent broadcast loss probability in training, on top of the mission's radio.extra_loss")
    p.add_argument("--config", default="{}", help='JSON {"algo": {overrides}} per algorithm')
    p.add_argument("--workers", type=int, default=1, help="processes for training and JSBSim runs")
    p.add_argument("--out-dir", default="flightlogs/bench-learning", help="checkpoints and MCAP logs; the evaluation sections' campaigns in OUT/campaign-*")
    p.add_argument("--json", metavar="PATH", default=None, help="write all figures as JSON")
    learning_eval.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    import torch  # lazily: the CLI builds its parser without loading torch

    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise FieldbciError(f"--sections: unknown {bad} (known: {', '.join(SECTIONS)})")
    missions = [load_mission(p.strip()) for p in args.missions.split(",") if p.strip()]
    try:
        per_algo = json.loads(args.config)
    except ValueError as exc:
        raise FieldbciError(f"--config is not JSON: {exc}") from None
    if not 0.0 <= args.extra_loss <= 1.0:
        raise FieldbciError(f"--extra-loss must be in [0, 1], got {args.extra_loss}")
    evals = [s for s in sections if s in EVAL_SECTIONS]
    # Every evaluation flag is checked before any section runs.
    eval_settings = learning_eval.settings(args, evals) if evals else None
    torch.set_num_threads(1)
    out: dict[str, Any] = {"note": "figures measured on shared CPUs are noisy"}
    if "env" in sections:
        batches = [int(b) for b in args.env_batch.split(",")]
        out["env"] = [env_speed(m, e) for m in missions for e in batches]
        for r in out["env"]:
            print(f"env  {r['mission']:<10} E={r['n_envs']:<5} N={r['n_followers']}  "
                  f"{r['follower_steps_per_s'] / 1e6:.2f} M follower-steps/s wall, "
                  f"{r['follower_steps_per_cpu_s'] / 1e6:.2f} M per CPU-s  ({r['env_steps_per_s']:.0f} env.step/s)")
    if "gap" in sections:
        out["gap"] = model_gap(missions[0])
        g = out["gap"]
        print(f"gap  point-mass vs JSBSim over {g['duration_s']:.0f} s: velocity RMS {g['vel_rms_mps']:.2f} m/s "
              f"(xy {g['vel_rms_xy_mps']:.2f}, z {g['vel_rms_z_mps']:.2f}), max {g['vel_max_mps']:.2f} m/s; "
              f"position drift after {g['duration_s']:.0f} s open loop {g['pos_final_m']:.2f} m")
    if "policy" in sections:
        out["policy"] = policy_latency()
        for kind, r in out["policy"].items():
            print(f"policy {kind:<7} act() for 8 followers: median {r['median_us']:.0f} us, p99 {r['p99_us']:.0f} us")
    if "compare" in sections:
        out["compare"] = compare(missions, args, per_algo)
    if eval_settings is not None:
        out.update(learning_eval.run(args, eval_settings))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2, default=str))
    return 0


# ---------------------------------------------------------------------------------- env
def env_speed(mission: Mission, n_envs: int, steps: int = 60) -> dict[str, Any]:
    env = FormationEnv(mission, EnvConfig(n_envs=n_envs, horizon_steps=400, seed=0))
    env.reset()
    for _ in range(5):
        env.step(env.expert_action)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(env.expert_action)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    fs = steps * n_envs * mission.n_followers
    # CPU time is the figure that survives other jobs on a shared machine (one thread).
    return {
        "mission": mission.name, "n_envs": n_envs, "n_followers": mission.n_followers,
        "env_steps_per_s": steps / dt, "follower_steps_per_s": fs / dt, "follower_steps_per_cpu_s": fs / cpu,
    }


# ---------------------------------------------------------------------------------- gap
def _profile(t_s: float) -> np.ndarray:
    if t_s < 4:
        return np.array([9.0, 0.0, 0.0])
    if t_s < 8:
        return np.array([0.0, 9.0, 0.0])
    if t_s < 10:
        return np.array([0.0, 0.0, -2.5])
    if t_s < 12:
        return np.array([0.0, 0.0, 1.5])
    if t_s < 22:
        w = 0.3 * (t_s - 12.0)
        return np.array([9.0 * math.cos(w), 9.0 * math.sin(w), 0.0])
    if t_s < 24:
        return np.array([-5.0, 3.0, 0.0])
    return np.zeros(3)


def model_gap(mission: Mission, duration_s: float = 28.0, cfg: EnvConfig | None = None) -> dict[str, Any]:
    """Fly the master of `mission` on JSBSim through the command profile, replay the same
    commands through `point_mass_step` from the same initial state, compare."""
    from fieldbci.dynamics.swarm import JSBSimSwarm

    cfg = cfg or EnvConfig()
    sw = JSBSimSwarm(mission, seed=0)
    ctl = sw.controller
    ctl.arm(0)
    ctl.set_position(0, sw.state().pos_ned_m[0] + np.array([0.0, 0.0, -15.0]))
    sw.step(400 * 8)  # take off and settle
    n = int(round(duration_s * 20))
    cmds = np.array([_profile(k * 0.05) for k in range(n)])
    pos_j, vel_j = [sw.state().pos_ned_m[0].copy()], [sw.state().vel_ned_mps[0].copy()]
    t0 = time.perf_counter()
    for k in range(n):
        ctl.set_velocity(0, cmds[k])
        sw.step(20)
        s = sw.state()
        pos_j.append(s.pos_ned_m[0].copy())
        vel_j.append(s.vel_ned_mps[0].copy())
    wall = time.perf_counter() - t0
    pj, vj = np.array(pos_j), np.array(vel_j)
    p, v, a = pj[0].copy(), vj[0].copy(), np.zeros(3)
    pm, vm = [p], [v]
    for k in range(n):
        p, v, a = point_mass_step(p, v, a, cmds[k], 0.05, cfg)
        pm.append(p)
        vm.append(v)
    pm_a, vm_a = np.array(pm), np.array(vm)
    ev = vm_a - vj
    ep = np.linalg.norm(pm_a - pj, axis=1)
    return {
        "duration_s": duration_s, "jsbsim_wall_s": wall,
        "vel_rms_mps": float(np.sqrt(np.mean(np.sum(ev**2, axis=1)))),
        "vel_rms_xy_mps": float(np.sqrt(np.mean(np.sum(ev[:, :2] ** 2, axis=1)))),
        "vel_rms_z_mps": float(np.sqrt(np.mean(ev[:, 2] ** 2))),
        "vel_max_mps": float(np.linalg.norm(ev, axis=1).max()),
        "pos_final_m": float(ep[-1]), "pos_max_m": float(ep.max()),
        "model": {k: getattr(cfg, k) for k in ("vel_tau_s", "accel_tau_s", "max_accel_xy_mps2", "max_accel_z_mps2")},
    }


# ------------------------------------------------------------------------------- policy
def policy_latency(n_followers: int = 8, steps: int = 400) -> dict[str, dict[str, float]]:
    from fieldbci.core.records import FollowerView, MasterBroadcast
    from fieldbci.learning.nets import BeliefActor, MlpActor
    from fieldbci.learning.obs import OBS_DIM
    from fieldbci.learning.policy import LearnedPolicy

    bc = MasterBroadcast(0, (1.0, 2.0, -20.0), (9.0, 0.0, 0.0), 0.3, (9.0, 0.2, 0.0), 0)
    views = [FollowerView(0, i, (1.0 + i, 0.0, -20.0), (9.0, 0.0, 0.0), 0.3, (0.0, 3.0, 0.0), bc, 0.05,
                          (9.0, 0.0, 0.0)) for i in range(n_followers)]
    out: dict[str, dict[str, float]] = {}
    for kind, actor in (("mlp", MlpActor(OBS_DIM)), ("belief", BeliefActor(OBS_DIM))):
        pol = LearnedPolicy(actor.eval(), {"algorithm": kind})
        pol.reset(n_followers)
        for _ in range(20):
            pol.act(views)
        times = []
        for _ in range(steps):
            t0 = time.perf_counter()
            pol.act(views)
            times.append((time.perf_counter() - t0) * 1e6)
        times.sort()
        out[kind] = {"median_us": statistics.median(times), "p99_us": times[int(0.99 * len(times)) - 1]}
    return out


# ------------------------------------------------------------------------------ compare
def _train_job(job: dict[str, Any]) -> dict[str, Any]:
    import torch  # lazily: the CLI builds its parser without loading torch

    from fieldbci.learning.demos import Demos
    from fieldbci.learning.train import TrainOptions, train_and_save

    torch.set_num_threads(1)
    mission = load_mission(job["mission_path"])
    demos = Demos.load(job["demos"], mission=mission)
    opts = TrainOptions(
        algo=job["algo"], total_env_steps=job["steps"], seed=job["seed"],
        env=EnvConfig(n_envs=job["envs"], horizon_steps=job["horizon"], extra_loss_prob=job["extra_loss"]),
        algo_config=job["config"],
        eval_every_iters=0,
    )
    res = train_and_save(mission, opts, job["ckpt"], demos=demos, command="fieldbci bench learning")
    return {**job, "train_wall_s": res.wall_s, "env_eval": res.header["figures"]["final_eval"]}


def _eval_job(job: dict[str, Any]) -> str:
    import torch  # lazily: the CLI builds its parser without loading torch

    from fieldbci.headless.runner import run_headless
    from fieldbci.learning.policy import load_policy
    from fieldbci.telemetry import FlightLog

    torch.set_num_threads(1)
    mission = load_mission(job["mission_path"])
    policy = load_policy(job["ckpt"])
    log = FlightLog.create(job["log"], mission=mission, seed=job["run_seed"], speed=0.0, source="bench",
                           policy_algo=policy.algo, policy_sha256=policy.sha256)
    try:
        run_headless(mission, follower_policy=policy, seed=job["run_seed"], log=log)
    finally:
        log.close()
    return str(job["log"])


def _map(fn: Any, jobs: list[dict[str, Any]], workers: int) -> list[Any]:
    if workers <= 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(fn, jobs))


def compare(missions: list[Mission], args: argparse.Namespace, per_algo: dict[str, Any]) -> dict[str, Any]:
    from fieldbci.learning.algos import TRAINERS
    from fieldbci.learning.train import OBSERVATION_ONLY_ALGOS, TrainOptions, record_demos
    from fieldbci.scoring import score_logs
    from fieldbci.scoring.aggregate import comparison_table, mean_ci95

    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    missing = [a for a in algos if a not in TRAINERS]
    if missing:
        raise FieldbciError(f"--algos: not available {missing} (available: {', '.join(sorted(TRAINERS))})")
    seeds = [int(s) for s in args.seeds.split(",")]
    runs_per_seed = max(1, math.ceil((20 if args.runs is None else args.runs) / len(seeds)))
    root = Path(args.out_dir)
    result: dict[str, Any] = {"algos": algos, "seeds": seeds, "steps": args.steps, "runs_per_seed": runs_per_seed,
                              "demo_episodes": args.demo_episodes, "demo_noise_mps": args.demo_noise,
                              "extra_loss_prob": args.extra_loss, "envs": args.envs, "horizon": args.horizon,
                              "config": per_algo}
    for mission in missions:
        mdir = root / mission.name
        mdir.mkdir(parents=True, exist_ok=True)
        train_jobs = []
        for seed in seeds:
            demos_path = mdir / f"demos-seed{seed}.npz"
            # Exactly the demonstrations `fieldbci train --seed S` records with the same flags,
            # so a bench checkpoint can be remade with the train command.
            record_demos(mission, TrainOptions(
                algo=algos[0], total_env_steps=args.steps, seed=seed, demo_episodes=args.demo_episodes,
                demo_noise_mps=args.demo_noise,
                env=EnvConfig(n_envs=args.envs, horizon_steps=args.horizon, extra_loss_prob=args.extra_loss),
            )).save(demos_path)
            clean_path = mdir / f"demos-seed{seed}-clean.npz"
            if any(a in OBSERVATION_ONLY_ALGOS for a in algos) and args.demo_noise > 0.0:
                # Observation-only learners imitate the clean expert's flight (see demo_noise_for).
                record_demos(mission, TrainOptions(
                    algo="ilpo", total_env_steps=args.steps, seed=seed, demo_episodes=args.demo_episodes,
                    env=EnvConfig(n_envs=args.envs, horizon_steps=args.horizon, extra_loss_prob=args.extra_loss),
                )).save(clean_path)
            for algo in algos:
                train_jobs.append({
                    "mission_path": mission.source, "algo": algo, "seed": seed, "steps": args.steps,
                    "envs": args.envs, "horizon": args.horizon, "extra_loss": args.extra_loss,
                    "config": per_algo.get(algo, {}),
                    "demos": str(clean_path if algo in OBSERVATION_ONLY_ALGOS and args.demo_noise > 0.0 else demos_path),
                    "ckpt": str(mdir / f"{algo}-seed{seed}.pt"),
                })
        trained = _map(_train_job, train_jobs, args.workers)
        eval_jobs = [
            {"mission_path": mission.source, "ckpt": t["ckpt"], "run_seed": 1000 + t["seed"] * runs_per_seed + r,
             "log": str(mdir / f"{t['algo']}-seed{t['seed']}-run{r}.mcap"), "algo": t["algo"]}
            for t in trained for r in range(runs_per_seed)
        ]
        logs = _map(_eval_job, eval_jobs, args.workers)
        scores = score_logs(logs)
        per: dict[str, Any] = {}
        for algo in algos:
            group = next((g for g in scores["groups"] if g["policy_algo"] == algo), None)
            walls = [t["train_wall_s"] for t in trained if t["algo"] == algo]
            per[algo] = {
                "n_runs": group["n_runs"] if group else 0,
                "metrics": {k: group["metrics"][k] for k in COMPARE_KEYS} if group else {},
                "train_wall_s": mean_ci95(walls),
                "env_eval_normalized_reward": mean_ci95(
                    [t["env_eval"]["normalized_reward"] for t in trained if t["algo"] == algo]),
                "env_eval_slot_error_m": mean_ci95(
                    [t["env_eval"]["slot_error_m"] for t in trained if t["algo"] == algo]),
            }
        result[mission.name] = per
        print(f"compare {mission.name}: {len(algos)} algorithms x {len(seeds)} seeds, {args.steps} env steps each,"
              f" {runs_per_seed * len(seeds)} JSBSim runs per algorithm")
        print(comparison_table(scores, COMPARE_KEYS))
        for algo in algos:
            w = per[algo]["train_wall_s"]
            print(f"  {algo:<7} training wall {w['mean']:.0f} s" + (f" +- {w['ci95']:.0f}" if w["ci95"] else ""))
    return result


__all__ = ["compare", "env_speed", "model_gap", "policy_latency"]
