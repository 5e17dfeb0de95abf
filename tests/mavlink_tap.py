#!/usr/bin/env python3
"""A relay between the bridge and a simulator that listens on TCP, writing the simulator's truth.

The bridge connects to `--listen`; the relay connects to the simulator at `--to` and passes
every byte both ways unchanged. From the simulator's side it reads HIL_STATE_QUATERNION (a
simulator's ground truth) and writes one row per message to `--points`: `x,y,z,t` in the stack's
frame (ENU metres about `--home`, flat earth as the bridge converts; `t` the simulator's stamp
less its first message's, as the bridge's plant time), which `igc field --points` reads to give
the true distance to the curve. jMAVSim sends its NED z in mm as `alt`: `--alt-as-ned-z-mm`.

    python3 tests/mavlink_tap.py --listen 4560 --to 127.0.0.1:4561 \\
        --home 47.397742,8.545594,488 --alt-as-ned-z-mm --points out/truth.csv
"""

import argparse
import math
import socket
import sys
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

EARTH_RADIUS_M = 6378137.0


def close(sock):
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()


def connect(host, port, timeout_s):
    """Connects to the simulator, retrying while it starts (a JVM takes seconds)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return socket.create_connection((host, port))
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                sys.exit(f"mavlink_tap: nothing listens on {host}:{port} after {timeout_s} s")
            time.sleep(0.2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", type=int, required=True, help="TCP port the bridge connects to")
    ap.add_argument("--to", required=True, help="HOST:PORT the simulator listens on")
    ap.add_argument("--home", required=True, help="lat,lon,alt of the scenario's hil.home")
    ap.add_argument("--alt-as-ned-z-mm", action="store_true",
                    help="the simulator's `alt` is its NED z in mm (jMAVSim)")
    ap.add_argument("--points", required=True, help="CSV written: x,y,z,t of each truth")
    a = ap.parse_args()
    lat0, lon0, alt0 = (float(v) for v in a.home.split(","))
    host, port = a.to.rsplit(":", 1)

    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", a.listen))
    server.listen(1)
    print(f"mavlink_tap: listening on {a.listen}", flush=True)
    sim = connect(host, int(port), timeout_s=60.0)
    bridge, _ = server.accept()
    server.close()
    for s in (sim, bridge):
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    out = open(a.points, "w")
    out.write("x,y,z,t\n")

    def upward():
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        first_usec = None
        while True:
            data = sim.recv(65536)
            if not data:
                break
            try:
                bridge.sendall(data)
            except OSError:
                break
            for m in parser.parse_buffer(data) or []:
                kind = m.get_type()
                if kind in ("HIL_SENSOR", "HIL_STATE_QUATERNION") and first_usec is None:
                    first_usec = m.time_usec
                if kind != "HIL_STATE_QUATERNION":
                    continue
                north = math.radians(m.lat * 1e-7 - lat0) * EARTH_RADIUS_M
                east = (math.radians(m.lon * 1e-7 - lon0) * EARTH_RADIUS_M
                        * math.cos(math.radians(lat0)))
                up = -m.alt / 1000.0 if a.alt_as_ned_z_mm else m.alt / 1000.0 - alt0
                out.write(f"{east!r},{north!r},{up!r},{(m.time_usec - first_usec) / 1e6!r}\n")
        close(bridge)

    relay = threading.Thread(target=upward)
    relay.start()
    while True:
        try:
            data = bridge.recv(65536)
            if not data:
                break
            sim.sendall(data)
        except OSError:
            break
    # Either side's end ends the relay: shutting the other down wakes the thread reading it.
    close(sim)
    relay.join()
    close(bridge)
    out.close()


if __name__ == "__main__":
    main()
