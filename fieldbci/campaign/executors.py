"""Executors: fly tasks, hand each result back as it comes, enforce the per-run time limit.

Both have `run(items, on_result)` where items are (key, task) pairs and `on_result(key,
result)` is called in the driver's thread once per item, in completion order. A run past
its limit is killed (its worker process or its Ray task) and reported as a failed result.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from fieldbci.campaign.execute import run_one, single_thread

log = logging.getLogger(__name__)

OnResult = Callable[[str, dict[str, Any]], None]
Items = Sequence[tuple[str, dict[str, Any]]]


def failed_result(error: str, wall_s: float) -> dict[str, Any]:
    return {"status": "failed", "error": error, "score": None, "wall_s": wall_s, "cpu_s": float("nan"),
            "log_path": "", "host": ""}


def _watch_parent(parent_pid: int) -> None:
    # A worker whose driver died (SIGKILL) stops at once instead of flying its run to the end:
    # the rerun would otherwise race it for the same log file.
    while True:
        if os.getppid() != parent_pid:
            os._exit(3)
        time.sleep(0.5)


def _warm_up() -> None:
    # Import the heavy stack before the first task, so a run's wall time is the run's.
    import fieldbci.headless.runner
    import fieldbci.scoring
    import fieldbci.trial.trial  # noqa: F401


def _worker_main(conn: Connection, parent_pid: int) -> None:
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    single_thread()
    _warm_up()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(run_one(task))


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.key: str | None = None
        self.started = 0.0

    def kill(self) -> None:
        self.proc.kill()
        self.proc.join(timeout=10)
        self.conn.close()


class LocalPool:
    """`workers` spawned processes (fresh interpreters: no state shared with the driver)."""

    name = "local"

    def __init__(self, workers: int, timeout_s: float) -> None:
        if workers < 1:
            raise ValueError("workers must be >= 1")
        self.workers = workers
        self.timeout_s = timeout_s

    def run(self, items: Items, on_result: OnResult) -> None:
        ctx = mp.get_context("spawn")
        queue = deque(items)
        pool = [_Worker(ctx) for _ in range(min(self.workers, len(queue)))]
        try:
            while True:
                for w in pool:
                    if w.key is None and queue:
                        w.key, task = queue.popleft()
                        w.started = time.monotonic()
                        w.conn.send(task)
                busy = [w for w in pool if w.key is not None]
                if not busy:
                    return
                next_deadline = min(w.started for w in busy) + self.timeout_s
                ready = wait([w.conn for w in busy], timeout=max(0.05, min(1.0, next_deadline - time.monotonic())))
                for i, w in enumerate(pool):
                    if w.key is None:
                        continue
                    key = w.key
                    if w.conn in ready:
                        try:
                            result = w.conn.recv()
                        except (EOFError, OSError):
                            code = w.proc.exitcode
                            w.kill()
                            pool[i] = _Worker(ctx)
                            on_result(key, failed_result(f"worker process died (exit code {code})",
                                                         time.monotonic() - w.started))
                            continue
                        w.key = None
                        on_result(key, result)
                    elif time.monotonic() - w.started > self.timeout_s:
                        w.kill()
                        pool[i] = _Worker(ctx)
                        on_result(key, failed_result(f"timeout: run exceeded timeout_s={self.timeout_s:g} s (killed)",
                                                     time.monotonic() - w.started))
        except BaseException:
            # Interrupted (SIGINT) or the driver failed: the runs in flight are lost anyway.
            for w in pool:
                w.kill()
            raise
        finally:
            for w in pool:
                if w.proc.is_alive():
                    with contextlib.suppress(OSError):
                        w.conn.send(None)
            for w in pool:
                w.proc.join(timeout=5)
                if w.proc.is_alive():
                    w.kill()


def _ray_run(task: dict[str, Any]) -> dict[str, Any]:
    single_thread()
    return run_one(task)


def _ray_warm_up(hold_s: float) -> int:
    single_thread()
    _warm_up()
    # Held a moment, so that every slot's warm-up lands on a worker of its own (a worker done at
    # once would take the next warm-up too and leave another worker cold).
    time.sleep(hold_s)
    return os.getpid()


class RayExecutor:
    """Every run a Ray task with one CPU, on a local instance of `workers` CPUs (address
    None) or the cluster at `address` (whose nodes must have fieldbci installed and see the
    output directory, as Ray Tune's storage path)."""

    name = "ray"

    def __init__(self, address: str | None, workers: int, timeout_s: float) -> None:
        self.address = address
        self.workers = workers
        self.timeout_s = timeout_s

    @staticmethod
    def init_local(workers: int) -> None:
        """A local Ray instance of `workers` CPUs, as campaigns use it."""
        import ray

        # The workers inherit the driver's environment: no job runtime_env, whose workers Ray
        # starts apart from the ones it prestarts for the driver.
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)

    @staticmethod
    def warm_up(slots: int) -> None:
        """Import the stack in `slots` Ray workers before the first run, as the local pool's
        workers do at spawn: a run's wall time (and its time limit) is then the run's, not a
        worker's start-up. Ray keeps the workers for the job's tasks."""
        import ray

        warm = ray.remote(num_cpus=1, max_retries=0)(_ray_warm_up)
        ray.get([warm.remote(0.5) for _ in range(slots)])

    def run(self, items: Items, on_result: OnResult) -> None:
        import ray

        started_here = not ray.is_initialized()
        if started_here:
            if self.address is None:
                self.init_local(self.workers)
            else:
                ray.init(address=self.address, log_to_driver=False)
        try:
            remote = ray.remote(num_cpus=1, max_retries=0)(_ray_run)
            # As many in flight as the cluster has CPUs: a run's clock starts when it is
            # submitted, and a killed driver loses only what was in flight.
            slots = max(1, int(ray.cluster_resources().get("CPU", self.workers)))
            if items:
                self.warm_up(slots)
            queue = deque(items)
            flying: dict[Any, tuple[str, float]] = {}
            while queue or flying:
                while queue and len(flying) < slots:
                    key, task = queue.popleft()
                    flying[remote.remote(task)] = (key, time.monotonic())
                done, _ = ray.wait(list(flying), num_returns=1, timeout=0.5)
                for ref in done:
                    key, t0 = flying.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as exc:  # the task's worker died: a failed run
                        result = failed_result(f"ray task failed: {type(exc).__name__}: {exc}".splitlines()[0],
                                               time.monotonic() - t0)
                    on_result(key, result)
                now = time.monotonic()
                for ref, (key, t0) in list(flying.items()):
                    if now - t0 > self.timeout_s:
                        ray.cancel(ref, force=True)
                        flying.pop(ref)
                        on_result(key, failed_result(f"timeout: run exceeded timeout_s={self.timeout_s:g} s (killed)",
                                                     now - t0))
        finally:
            if started_here:
                ray.shutdown()
