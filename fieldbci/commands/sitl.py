"""`fieldbci sitl MISSION`: serve every vehicle of a mission over MAVLink until Ctrl-C."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.mission import load_mission
from fieldbci.shim import SitlServer


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("sitl", help="serve a mission's vehicles as PX4-like MAVLink autopilots")
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--speed", type=float, default=1.0, help="sim time per wall time, 1..20 (default 1)")
    p.add_argument("--base-port", type=int, default=14540,
                   help="vehicle k sends to 127.0.0.1:(P + k) and listens on P + 40 + k (default 14540)")
    p.add_argument("--bind", default="127.0.0.1", help="address the vehicles bind (default 127.0.0.1)")
    p.add_argument("--seed", type=int, default=0, help="random seed of sensor noise and gusts")
    p.add_argument("--verbose", action="store_true", help="log every event")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not 1.0 <= args.speed <= 20.0:
        raise FieldbciError(f"--speed must be within [1, 20], got {args.speed:g}")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(message)s")
    mission = load_mission(args.mission)
    server = SitlServer(mission, speed=args.speed, base_port=args.base_port, bind=args.bind, seed=args.seed)
    server.start()
    for k, url in enumerate(server.urls()):
        role = "master" if k == 0 else f"follower {k}"
        print(f"uav{k} ({role}, sysid {k + 1}): {url}  (vehicle port {args.bind}:{server.vehicle_port(k)})")
    print(f"serving {mission.n_vehicles} vehicles of {mission.name!r} at {args.speed:g}x; Ctrl-C to stop",
          flush=True)

    def _stop(signum: int, _frame: object) -> None:
        server.stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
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
