"""`fieldbci log info LOG`: what a flight log holds (topics, counts, time span, metadata)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from fieldbci.core.units import NS_PER_S
from fieldbci.telemetry.reader import read_log


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("log", help="inspect flight logs")
    sub = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    info = sub.add_parser("info", help="topics, message counts, time span, metadata, truncated or not")
    info.add_argument("logs", nargs="+", metavar="LOG", help="flight log(s), .mcap")
    info.add_argument("--json", action="store_true", help="print one JSON object per log")
    info.add_argument("--yaml", action="store_true", help="also print the mission YAML as flown")
    info.set_defaults(func=run)


def _info(path: str) -> dict[str, Any]:
    data = read_log(path, require_mission=False)
    t0, t1 = data.time_span_ns()
    topics = [
        {"topic": name, "schema": t.schema_name, "messages": len(t),
         "start_s": round(float(t.t_ns.min()) / NS_PER_S, 3) if len(t) else None,
         "end_s": round(float(t.t_ns.max()) / NS_PER_S, 3) if len(t) else None}
        for name, t in sorted(data.topics.items())
    ]
    return {
        "log": str(data.path),
        "bytes": data.file_size,
        "library": data.library,
        "truncated": data.truncated,
        "truncation_reason": data.truncation_reason,
        "closed_cleanly": data.closed_cleanly,
        "chunks": data.chunks,
        "messages": data.message_count,
        "start_s": t0 / NS_PER_S,
        "end_s": t1 / NS_PER_S,
        "duration_s": (t1 - t0) / NS_PER_S,
        "metadata": data.metadata,
        "topics": topics,
    }


def run(args: argparse.Namespace) -> int:
    for path in args.logs:
        info = _info(path)
        if args.json:
            if not args.yaml:
                for rec in info["metadata"].values():
                    rec.pop("mission_yaml", None)
            print(json.dumps(info))
            continue
        state = "TRUNCATED: " + info["truncation_reason"] if info["truncated"] else "complete"
        print(f"log:       {info['log']} ({info['bytes']} bytes, {info['chunks']} chunks, {state})")
        print(f"library:   {info['library']}")
        print(f"messages:  {info['messages']}")
        print(f"time span: {info['start_s']:.3f} .. {info['end_s']:.3f} s sim time ({info['duration_s']:.3f} s)")
        for name, rec in info["metadata"].items():
            print(f"metadata {name}:")
            for key, value in rec.items():
                if key == "mission_yaml" and not args.yaml:
                    value = f"<{len(value.splitlines())} lines; --yaml shows it>"
                elif "\n" in value:
                    value = "\n" + "\n".join(f"      {line}" for line in value.splitlines())
                print(f"  {key}: {value}")
        print("topics:")
        width = max((len(t["topic"]) for t in info["topics"]), default=5)
        for t in info["topics"]:
            span = f"{t['start_s']:.3f} .. {t['end_s']:.3f} s" if t["messages"] else "-"
            print(f"  {t['topic']:<{width}}  {t['messages']:>8}  {t['schema']:<22}  {span}")
        sys.stdout.flush()
    return 0
