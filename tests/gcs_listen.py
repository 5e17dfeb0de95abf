#!/usr/bin/env python3
"""gcs_listen: a ground station for tests: receives the stack's telemetry with pymavlink.

    python3 tests/gcs_listen.py [--port 14550] [--host 0.0.0.0] [--seconds S] [--count N]
        --out FILE.csv

Binds UDP HOST:PORT, prints `gcs: listening on PORT` (flushed), receives MAVLink 2 (dialect
common) for S seconds of wall time (default 10; the clock starts when it listens) or until N
valid messages of any type have arrived, whichever is first. It writes one CSV row per
LOCAL_POSITION_NED and ATTITUDE_QUATERNION message, in arrival order:

    msg,sysid,compid,time_boot_ms,x,y,z,vx,vy,vz,q1,q2,q3,q4

(`msg` is LOCAL_POSITION_NED or ATTITUDE_QUATERNION; the other message's columns are empty;
floats in Python's shortest round-trip form, i.e. the float32 values the messages carry). It counts
HEARTBEAT and POSITION_TARGET_LOCAL_NED (and everything else) and, at the end, prints one line
`gcs: summary {...}` (JSON: counts per message type, bad data, senders, first and last
time_boot_ms, seconds listened) and exits 0. Errors are one line (`gcs: error: ...`), exit 2.
It only listens: it sends nothing (no GCS heartbeat).
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import select  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

try:
    from pymavlink.dialects.v20 import common as mavlink2
except ImportError as e:  # pragma: no cover
    sys.stderr.write(f"gcs: error: pymavlink is missing ({e}); pip install -r tests/requirements.txt\n")
    sys.exit(2)

HEADER = ["msg", "sysid", "compid", "time_boot_ms", "x", "y", "z", "vx", "vy", "vz", "q1", "q2", "q3", "q4"]


class OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        sys.stderr.write(f"gcs: error: {message} (see --help)\n")
        sys.exit(2)


def listen(sock, seconds, count, writer, out=sys.stdout):
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    counts = {}
    senders = {}
    bad = 0
    valid = 0
    first_t = last_t = None
    t0 = time.monotonic()
    end = t0 + seconds
    while count is None or valid < count:
        left = end - time.monotonic()
        if left <= 0:
            break
        r, _, _ = select.select([sock], [], [], left)
        if not r:
            continue
        data, addr = sock.recvfrom(65536)
        for m in mav.parse_buffer(data) or []:
            t = m.get_type()
            if t == "BAD_DATA":
                bad += 1
                continue
            valid += 1
            counts[t] = counts.get(t, 0) + 1
            key = f"{m.get_srcSystem()}/{m.get_srcComponent()}@{addr[0]}:{addr[1]}"
            senders[key] = senders.get(key, 0) + 1
            if t == "LOCAL_POSITION_NED":
                writer.writerow([t, m.get_srcSystem(), m.get_srcComponent(), m.time_boot_ms,
                                 repr(m.x), repr(m.y), repr(m.z), repr(m.vx), repr(m.vy), repr(m.vz),
                                 "", "", "", ""])  # fmt: skip
            elif t == "ATTITUDE_QUATERNION":
                writer.writerow([t, m.get_srcSystem(), m.get_srcComponent(), m.time_boot_ms,
                                 "", "", "", "", "", "",
                                 repr(m.q1), repr(m.q2), repr(m.q3), repr(m.q4)])  # fmt: skip
            else:
                continue
            first_t = m.time_boot_ms if first_t is None else first_t
            last_t = m.time_boot_ms
            if count is not None and valid >= count:
                break
    return {
        "messages": valid,
        "counts": counts,
        "heartbeats": counts.get("HEARTBEAT", 0),
        "position_targets": counts.get("POSITION_TARGET_LOCAL_NED", 0),
        "rows": counts.get("LOCAL_POSITION_NED", 0) + counts.get("ATTITUDE_QUATERNION", 0),
        "bad_data": bad,
        "senders": senders,
        "first_time_boot_ms": first_t,
        "last_time_boot_ms": last_t,
        "seconds": round(time.monotonic() - t0, 3),
    }


def main(argv=None):
    ap = OneLineParser(description="Ground-station telemetry listener (see the module docstring)")
    ap.add_argument("--port", type=int, default=14550)
    ap.add_argument("--host", default="0.0.0.0")
    ap.add_argument("--seconds", type=float, default=10.0, metavar="S")
    ap.add_argument("--count", type=int, metavar="N", help="stop after N valid messages")
    ap.add_argument("--out", required=True, metavar="FILE.csv")
    args = ap.parse_args(argv)
    if not (0 <= args.port <= 65535):
        ap.error(f"--port must be 0..65535, got {args.port}")
    if not (args.seconds >= 0):
        ap.error(f"--seconds must be non-negative, got {args.seconds}")
    if args.count is not None and args.count < 1:
        ap.error(f"--count must be positive, got {args.count}")
    try:
        f = open(args.out, "w", newline="")
    except OSError as e:
        sys.stderr.write(f"gcs: error: cannot write {args.out}: {e.strerror}\n")
        return 2
    try:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.bind((args.host, args.port))
    except OSError as e:
        sys.stderr.write(f"gcs: error: cannot bind UDP {args.host}:{args.port}: {e.strerror or e}\n")
        return 2
    print(f"gcs: listening on {sock.getsockname()[1]}", flush=True)
    with f:
        w = csv.writer(f)
        w.writerow(HEADER)
        try:
            summary = listen(sock, args.seconds, args.count, w)
        except KeyboardInterrupt:
            sys.stderr.write("gcs: error: interrupted\n")
            return 130
    sock.close()
    print("gcs: summary " + json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
