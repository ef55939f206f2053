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
exits 1; no reply within ``--timeout`` exits 2; a session that cannot be
opened (no router there, or one that refuses the certificate) exits 5 with
the reason on stderr.

``--states N`` first reads the robots' own states
(``swarm/{ns}/agent/*/state``, CONTRACT.md "Key expressions") until it has
one from N different agents, and prints them before the reply as one JSON
line ``{"states": [...]}``: the latest state of each, in id order, with
the fields of the message (``t``, ``id``, ``p``, ``v``, ``q_wxyz``, ``w``,
``mode``, ...). Fewer than N agents within ``--timeout`` exits 3 and names
the ones seen.

Secured deployment (CONTRACT.md "Secured deployment"): against a swarm
started with ``swarm up --secure DIR`` (keys from ``swarm keys init DIR``),
``--secure DIR`` connects over TLS with mutual authentication, with the
standard Zenoh TLS settings::

    transport/link/tls/root_ca_certificate = DIR/ca.pem
    transport/link/tls/connect_certificate = DIR/{identity}.pem
    transport/link/tls/connect_private_key = DIR/{identity}.key
    transport/link/tls/enable_mtls         = true

The identity is ``--identity NAME`` (default ``operator``: the identity
allowed to read states, query the coordinator and command the swarm), the
endpoint ``tls/127.0.0.1:7447`` unless ``--connect`` names another
``tls/`` one (plain ``tcp/`` is refused in this mode, as by the swarm's own
binaries); multicast scouting stays off, so the client talks only to the
router that enforces the access rules. Everything else, the output
included, is as without ``--secure``::

    .venv/bin/python docs/examples/capt_query.py --secure keys --states 6
"""

import argparse
import json
import os
import sys
import threading
import time

import msgpack
import zenoh

PLAIN_ENDPOINT = "tcp/127.0.0.1:7447"
SECURE_ENDPOINT = "tls/127.0.0.1:7447"


def tls_settings(secure_dir, identity):
    """The Zenoh TLS settings of the secured deployment, as (key, path) pairs.

    Raises ValueError naming the first file that is missing.
    """
    files = [
        ("transport/link/tls/root_ca_certificate", os.path.join(secure_dir, "ca.pem")),
        ("transport/link/tls/connect_certificate", os.path.join(secure_dir, f"{identity}.pem")),
        ("transport/link/tls/connect_private_key", os.path.join(secure_dir, f"{identity}.key")),
    ]
    for _, path in files:
        if not os.path.isfile(path):
            raise ValueError(f"--secure {secure_dir}: no file {path} (made by `swarm keys init {secure_dir}`)")
    return files


def zenoh_config(args):
    """A client configuration: one router, scouting off, TLS with --secure."""
    if args.connect is None:
        args.connect = SECURE_ENDPOINT if args.secure else PLAIN_ENDPOINT
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.secure:
        if not args.connect.startswith("tls/"):
            raise ValueError(f"--secure needs a tls/ endpoint, not {args.connect}")
        for key, path in tls_settings(args.secure, args.identity):
            conf.insert_json5(key, json.dumps(path))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    return conf


def read_states(session, ns, n, timeout_s):
    """The latest state of each agent until n agents were heard, by id.

    Returns (states by id, True) or, after timeout_s, what was seen and False.
    """
    latest = {}
    lock = threading.Lock()
    enough = threading.Event()

    def on_state(sample):
        # agent/{id}/state: the id comes from the key the router delivered
        try:
            agent = int(str(sample.key_expr).split("/")[-2])
            state = msgpack.unpackb(sample.payload.to_bytes())
        except Exception:  # not a state: skip it, keep the callback short
            return
        with lock:
            latest[agent] = state
            if len(latest) >= n:
                enough.set()

    sub = session.declare_subscriber(f"swarm/{ns}/agent/*/state", on_state)
    got = enough.wait(timeout_s)
    sub.undeclare()
    with lock:
        return dict(latest), got


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--connect",
        default=None,
        help=f"Zenoh endpoint of a router or the coordinator (default {PLAIN_ENDPOINT}, with --secure {SECURE_ENDPOINT})",
    )
    ap.add_argument("--ns", default="default", help="swarm namespace")
    ap.add_argument("--timeout", type=float, default=10.0, help="query (and --states) timeout, s")
    ap.add_argument("--bad", action="store_true", help="send an invalid request (5 robots, 4 goals)")
    ap.add_argument("--states", type=int, default=0, metavar="N", help="first print the states of N agents")
    ap.add_argument("--secure", metavar="DIR", help="TLS with mutual authentication, keys from `swarm keys init DIR`")
    ap.add_argument("--identity", default="operator", help="with --secure: the certificate DIR/NAME.pem (default operator)")
    args = ap.parse_args()

    starts = [[float(i), 0.0, 1.0] for i in range(4)]
    goals = [[float(3 - i), 2.0, 1.5] for i in range(4)]
    if args.bad:
        starts.append([9.0, 9.0, 1.0])
    request = {"starts": starts, "goals": goals, "radius": 0.1, "v_max": 1.0}

    try:
        conf = zenoh_config(args)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 4
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        how = f"--secure {args.secure} as {args.identity}" if args.secure else "without --secure"
        print(f"cannot open a Zenoh session to {args.connect} ({how}): {e}", file=sys.stderr)
        return 5
    with session:
        if args.states > 0:
            t0 = time.monotonic()
            states, got = read_states(session, args.ns, args.states, args.timeout)
            if not got:
                print(
                    f"states of {len(states)} agents {sorted(states)} within {args.timeout} s, "
                    f"expected {args.states}",
                    file=sys.stderr,
                )
                return 3
            print(json.dumps({"states": [states[k] for k in sorted(states)]}))
            print(f"states of {len(states)} agents in {time.monotonic() - t0:.2f} s", file=sys.stderr)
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
