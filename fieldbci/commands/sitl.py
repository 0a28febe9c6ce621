"""`fieldbci sitl MISSION`: serve every vehicle of a mission over MAVLink until Ctrl-C."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from typing import Any

from fieldbci.commands import args as args_
from fieldbci.mission import load_mission
from fieldbci.shim import SitlServer


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("sitl", help="serve a mission's vehicles as PX4-like MAVLink autopilots")
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--speed", type=args_.speed_arg, default=1.0,
                   help="sim time per wall time, 0.1..20 (default 1); with a lockstep client an upper bound; "
                        "max (needs --lockstep-port): held until a lockstep client grants time, then as fast as "
                        "it keeps up")
    p.add_argument("--lockstep-port", type=int, default=None, metavar="P",
                   help="UDP port of the lockstep side channel (docs/lockstep.md; 0: chosen by the OS, printed); "
                        "a ground station that knows nothing of it flies the vehicles as without")
    p.add_argument("--base-port", type=int, default=14540,
                   help="vehicle k sends to 127.0.0.1:(P + k) and listens on P + 40 + k (default 14540; 0: free ports chosen at start, printed)")
    p.add_argument("--bind", default="127.0.0.1", help="address the vehicles bind (default 127.0.0.1)")
    p.add_argument("--seed", type=int, default=0, help="random seed of sensor noise and gusts")
    p.add_argument("--verbose", action="store_true", help="log every event")
    p.add_argument("--status-every", type=float, default=0.0, metavar="S",
                   help="print a clock/CPU status line to stderr every S wall seconds (0: never)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    args_.check_speed(args.speed, allow_max=args.lockstep_port is not None,
                      max_needs="a lockstep client (--lockstep-port)")
    args_.check_base_port(args.base_port)
    if args.lockstep_port is not None and args.lockstep_port != 0:
        args_.check_base_port(args.lockstep_port, "--lockstep-port")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(message)s")
    mission = load_mission(args.mission)
    # At --speed max the world waits for its lockstep client from the start: run freely, it
    # would be gone before anyone connected.
    server = SitlServer(mission, speed=args.speed, base_port=args.base_port, bind=args.bind, seed=args.seed,
                        lockstep_port=args.lockstep_port, lockstep=args.speed == float("inf"))
    server.start()
    for k, url in enumerate(server.urls()):
        role = "master" if k == 0 else f"follower {k}"
        print(f"uav{k} ({role}, sysid {k + 1}): {url}  (vehicle port {args.bind}:{server.vehicle_port(k)})")
    if server.lockstep_link is not None:
        print(f"lockstep: udp://{args.bind}:{server.lockstep_link.port} (G+int64 grants sim time, R releases)")
    speed = "max" if args.speed == float("inf") else f"{args.speed:g}x"
    print(f"serving {mission.n_vehicles} vehicles of {mission.name!r} at {speed}; Ctrl-C to stop",
          flush=True)

    def _stop(signum: int, _frame: object) -> None:
        server.stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    if args.status_every > 0:
        threading.Thread(target=_status_lines, args=(server, args.status_every), daemon=True).start()
    try:
        server.serve_forever()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    st = server.summary()
    print(f"stopped: {st['sim_s']:.1f} s simulated in {st['wall_s']:.1f} s "
          f"({st['sim_wall_ratio']:.2f}x), {st['datagrams_in']} datagrams in, {st['datagrams_out']} out",
          file=sys.stderr)
    return 0


def _status_lines(server: SitlServer, every_s: float) -> None:
    """Machine-readable lines for `fieldbci bench sitl`: sim and wall clocks, CPU of this process."""
    while not server.stopping:
        time.sleep(every_s)
        st = server.stats
        print(f"status sim_s={st.sim_s:.4f} wall_s={st.wall_s:.4f} cpu_s={time.process_time():.4f} "
              f"physics_s={st.physics_s:.4f} slips={st.clock_slips} lockstep={int(server.lockstep)}",
              file=sys.stderr, flush=True)
