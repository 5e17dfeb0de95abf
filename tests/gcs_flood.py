#!/usr/bin/env python3
"""gcs_flood: floods a running `igc-gcs` with PARAM_SETs, from another system's address and from
the ground station's own address, in real time.

    python3 tests/gcs_flood.py --port PORT [--rate 30000] [--seconds 5] [--system-id 1]

Binds UDP 127.0.0.1:PORT (where `igc launch ... --telemetry udpout:127.0.0.1:PORT` sends),
prints `ready` (flushed) and waits for the vehicle's heartbeat. Then the ground station
(255/190, a socket of its own) sends a heartbeat, which binds its address, and two phases of
`--seconds` each follow: `unauthorised` (250/190 from another socket) and `authorised` (the
ground station's socket and ids), each sending PARAM_SET k_v at `--rate` per second, paced in
batches of prebuilt frames (raw socket sends, so that Python reaches tens of thousands a
second). `--rate 0` sends nothing for the same time (the run the flood is compared with).
Prints one line `flood: {...}` (JSON: per phase the frames sent, the seconds taken and the
rate reached), exits 0; errors: `flood: error: ...`, exit 2.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from pymavlink.dialects.v20 import common as mav  # noqa: E402

BATCH = 200


def frames(system, sysid, n):
    """`n` PARAM_SET k_v frames of `system`/190 (values 5.000 .. 5.999, sequence numbers
    counting), prebuilt."""
    m = mav.MAVLink(None, srcSystem=system, srcComponent=190)
    return [
        m.param_set_encode(sysid, 1, b"k_v", 5.0 + (i % 1000) * 0.001, mav.MAV_PARAM_TYPE_REAL32).pack(m)
        for i in range(n)
    ]


def flood(sock, to, data, rate, seconds):
    """Sends `data` round robin at `rate` per second for `seconds`; (sent, seconds taken)."""
    start = time.monotonic()
    sent = 0
    if rate <= 0:
        time.sleep(seconds)
        return 0, seconds
    k = 0
    while True:
        elapsed = time.monotonic() - start
        if elapsed >= seconds:
            break
        due = int(rate * elapsed) + BATCH
        if sent >= due:
            time.sleep(BATCH / rate / 4)
            continue
        for _ in range(BATCH):
            try:
                sock.sendto(data[k], to)
            except (BlockingIOError, ConnectionRefusedError):
                pass
            k = (k + 1) % len(data)
            sent += 1
    return sent, time.monotonic() - start


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--rate", type=float, default=30000.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--system-id", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listen.bind(("127.0.0.1", args.port))
    except OSError as e:
        print(f"flood: error: {e}", flush=True)
        return 2
    print("ready", flush=True)
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    vehicle = None
    end = time.monotonic() + 30
    while vehicle is None and time.monotonic() < end:
        listen.settimeout(0.5)
        try:
            data, addr = listen.recvfrom(65536)
        except socket.timeout:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == args.system_id:
                vehicle = addr
    if vehicle is None:
        print("flood: error: no heartbeat from the vehicle", flush=True)
        return 2
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    station.sendto(
        gcs.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs),
        vehicle,
    )
    time.sleep(0.3)
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.1", 0))
    out = {"station": "%s:%d" % station.getsockname()}
    for name, sock, system in (("unauthorised", intruder, 250), ("authorised", station, 255)):
        sock.setblocking(False)
        data = frames(system, args.system_id, 2000)
        sent, took = flood(sock, vehicle, data, args.rate, args.seconds)
        out[name] = {"sent": sent, "seconds": took, "rate": sent / took}
    print("flood: " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
