#!/usr/bin/env python3
"""gcs_burst: the authorised ground station changes k_v thousands of times, as fast as it can.

    python3 tests/gcs_burst.py --port PORT [--sets N] [--window W] [--seconds S]

Binds UDP 127.0.0.1:PORT (where `igc launch ... --telemetry udpout:127.0.0.1:PORT` sends),
prints `ready` (flushed), waits for the vehicle's heartbeat, then from a socket of its own as
the ground station (255/190, bound by its heartbeat):

1. `burst`: N PARAM_SETs of k_v (5 + i/1000), sent back to back without waiting;
2. `window`: N more (100 + i/1000), at most W on their way at a time (a new one for each
   PARAM_VALUE of k_v that comes back).

A reader thread takes everything the vehicle sends (pymavlink, the reference implementation):
every PARAM_VALUE of k_v in the order it came, and the STATUSTEXTs about k_v. Prints one line
`burst: {...}` (JSON) and exits 0; errors: `burst: error: ...`, exit 2.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from pymavlink.dialects.v20 import common as mav  # noqa: E402


class Reader(threading.Thread):
    """Everything the vehicle sends to PORT."""

    def __init__(self, port):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Thousands of answers in a burst: a buffer that holds them (SO_RCVBUFFORCE needs
        # CAP_NET_ADMIN; SO_RCVBUF is capped by rmem_max).
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, 33, 16 << 20)  # SO_RCVBUFFORCE
        except OSError:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.lock = threading.RLock()
        self.addr = None
        self.heartbeat = threading.Event()
        self.values = []  # PARAM_VALUE k_v, in order
        self.texts = []  # STATUSTEXT starting with "k_v"

    def run(self):
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            self.addr = addr
            try:
                msgs = self.parser.parse_buffer(data) or []
            except mav.MAVError:
                continue
            with self.lock:
                for m in msgs:
                    t = m.get_type()
                    if t == "HEARTBEAT" and m.get_srcSystem() == 1:
                        self.heartbeat.set()
                    elif t == "PARAM_VALUE" and m.param_id == "k_v":
                        self.values.append(m.param_value)
                    elif t == "STATUSTEXT" and m.text.startswith("k_v"):
                        self.texts.append(m.text)

    def count(self):
        with self.lock:
            return len(self.values)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--sets", type=int, default=2000)
    ap.add_argument("--window", type=int, default=48)
    ap.add_argument("--seconds", type=float, default=20.0)
    a = ap.parse_args()
    reader = Reader(a.port)
    reader.start()
    print("ready", flush=True)
    if not reader.heartbeat.wait(a.seconds):
        raise RuntimeError("no heartbeat from the vehicle")
    deadline = time.monotonic() + a.seconds
    vehicle = reader.addr
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(msg):
        sock.sendto(msg.pack(gcs), vehicle)

    def k_v(value):
        return gcs.param_set_encode(1, 1, b"k_v", value, mav.MAV_PARAM_TYPE_REAL32)

    send(gcs.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    time.sleep(0.3)
    # 1. The burst: every set at once.
    before = reader.count()
    t0 = time.monotonic()
    for i in range(a.sets):
        send(k_v(5.0 + i / 1000.0))
    burst_send_s = time.monotonic() - t0
    # Until the answers stop (a datagram the vehicle's socket had no room for is never
    # answered: `igc-gcs` counts what it received).
    quiet_since, seen = time.monotonic(), reader.count()
    while time.monotonic() - quiet_since < 0.5 and time.monotonic() < deadline:
        time.sleep(0.01)
        if reader.count() != seen:
            quiet_since, seen = time.monotonic(), reader.count()
    burst_answers = reader.count() - before
    print(f"burst: {burst_answers} answers to {a.sets} sets", file=sys.stderr, flush=True)
    # 2. The window: at most W on their way.
    before = reader.count()
    sent = 0
    t0 = time.monotonic()
    while time.monotonic() < deadline:
        answered = reader.count() - before
        if answered >= a.sets:
            break
        if sent < a.sets and sent - answered < a.window:
            send(k_v(100.0 + sent / 1000.0))
            sent += 1
        else:
            time.sleep(0.0005)
    window_s = time.monotonic() - t0
    print(f"window: {sent} sets in {window_s:.2f} s", file=sys.stderr, flush=True)
    time.sleep(0.5)  # the last announcements
    with reader.lock:
        out = {
            "burst_sets": a.sets,
            "burst_send_s": round(burst_send_s, 4),
            "burst_answers": burst_answers,
            "window_sets": sent,
            "window_answers": reader.count() - before,
            "window_s": round(window_s, 3),
            "values": reader.values,
            "texts": reader.texts,
        }
    print("burst: " + json.dumps(out), flush=True)
    # The reader is a daemon blocked in its socket: leave without waiting for it.
    os._exit(0)


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # noqa: BLE001
        print(f"burst: error: {e}", flush=True)
        sys.exit(2)
