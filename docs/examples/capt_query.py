#!/usr/bin/env python3
"""Query the swarm coordinator's CAPT service from Python.

The request and reply are MessagePack maps with named fields
(CONTRACT.md, "CAPT query"); the key is ``swarm/{ns}/coordinator/capt``.

Install the two packages (versions in requirements.txt next to this file)::

    python3 -m venv .venv && .venv/bin/pip install -r docs/examples/requirements.txt

Start a coordinator (or a whole swarm: ``swarm demo`` listens on
tcp/127.0.0.1:7447) and run::

    .venv/bin/python docs/examples/capt_query.py --connect tcp/127.0.0.1:7447

It sends 4 robots on a line to 4 goals given in reverse order, prints the
reply as JSON on stdout and exits 0; a refused request (``--bad`` sends one
with more robots than goals) prints the coordinator's reason on stderr and
exits 1.
"""

import argparse
import json
import sys

import msgpack
import zenoh


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint of a router or the coordinator")
    ap.add_argument("--ns", default="default", help="swarm namespace")
    ap.add_argument("--timeout", type=float, default=10.0, help="query timeout, s")
    ap.add_argument("--bad", action="store_true", help="send an invalid request (5 robots, 4 goals)")
    args = ap.parse_args()

    starts = [[float(i), 0.0, 1.0] for i in range(4)]
    goals = [[float(3 - i), 2.0, 1.5] for i in range(4)]
    if args.bad:
        starts.append([9.0, 9.0, 1.0])
    request = {"starts": starts, "goals": goals, "radius": 0.1, "v_max": 1.0}

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        key = f"swarm/{args.ns}/coordinator/capt"
        replies = session.get(key, payload=msgpack.packb(request), timeout=args.timeout)
        for reply in replies:
            if reply.ok is not None:
                answer = msgpack.unpackb(reply.ok.payload.to_bytes())
                print(json.dumps(answer))
                return 0
            error = msgpack.unpackb(reply.err.payload.to_bytes())
            print(f"refused: {error.get('error', error)}", file=sys.stderr)
            return 1
    print(f"no reply from {key} within {args.timeout} s", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
