#!/usr/bin/env python3
"""gcs_flight: a pymavlink ground station flies a ground start through `igc-gcs`.

    python3 tests/gcs_flight.py --port PORT [--seconds S]

Binds UDP 127.0.0.1:PORT (where `igc launch ... --telemetry udpout:127.0.0.1:PORT` sends),
prints `ready` (flushed) and waits for the vehicle's heartbeat. Then, as the ground station
255/190 (a heartbeat every second, which binds its address at the vehicle's gate):

1. the vehicle is disarmed (`HEARTBEAT.base_mode` without `SAFETY_ARMED`) on the ground;
2. `MAV_CMD_NAV_TAKEOFF` (22) while disarmed: the `COMMAND_ACK` (PX4: refused);
3. `MAV_CMD_COMPONENT_ARM_DISARM` (400, param1 1): the ACK, then armed in the heartbeat;
4. `MAV_CMD_NAV_TAKEOFF` with param7 16 m above its `GLOBAL_POSITION_INT.alt` (an altitude
   above mean sea level, as PX4 takes it; the scenario's own take-off is 17 m): the ACK, the PX4
   mode AUTO.TAKEOFF, the height rising by 1 m (`LOCAL_POSITION_NED`, NED: z down), and the
   mission from 16 m up;
5. ARM_DISARM param1 0 in the air: the ACK (PX4: refused without param2 = 21196);
6. the mission (OFFBOARD), then `MAV_CMD_NAV_LAND` (21): the ACK, AUTO.LAND, and disarmed on
   the ground (the land detector).

Prints one line `flight: {...}` (JSON: each ACK's result, the modes seen in order, the heights)
and exits 0; errors: one line `flight: error: ...`, exit 2.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
# NAV_TAKEOFF's param7 as MAVSDK's action.takeoff() sends it: the configured take-off altitude.
NAN = float("nan")

# PX4's custom_mode: main mode in byte 2, sub mode in byte 3.
MODES = {
    (4, 1): "READY",
    (4, 2): "TAKEOFF",
    (4, 5): "RTL",
    (4, 6): "LAND",
    (6, 0): "OFFBOARD",
}


class Station:
    def __init__(self, port):
        self.link = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.last_beat = 0.0
        self.modes = []
        self.armed = None
        self.down_m = None  # LOCAL_POSITION_NED z (down), m
        self.alt_m = None  # GLOBAL_POSITION_INT alt (above mean sea level), m
        self.vehicle = None

    def beat(self):
        if time.monotonic() - self.last_beat >= 1.0:
            self.last_beat = time.monotonic()
            self.link.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def pump(self, timeout):
        """Reads what comes for `timeout` s; returns the messages."""
        out = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.beat()
            m = self.link.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.vehicle = m.get_srcSystem()
                self.armed = bool(m.base_mode & ARMED)
                main, sub = (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF
                name = MODES.get((main, sub), f"{main}.{sub}")
                if not self.modes or self.modes[-1] != name:
                    self.modes.append(name)
            elif t == "LOCAL_POSITION_NED":
                self.down_m = m.z
            elif t == "GLOBAL_POSITION_INT":
                self.alt_m = m.alt * 1e-3
            out.append(m)
        return out

    def until(self, what, timeout, check):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.1)
            if check():
                return
        raise RuntimeError(f"{what}: not within {timeout} s (modes {self.modes})")

    def command(self, cmd, p1=0.0, p2=0.0, p7=0.0):
        """Sends a COMMAND_LONG; the result of its COMMAND_ACK."""
        self.link.mav.command_long_send(self.vehicle, 1, cmd, 0, p1, p2, 0, 0, 0, 0, p7)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            for m in self.pump(0.1):
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m.result
        raise RuntimeError(f"no COMMAND_ACK of {cmd}")


def fly(port, seconds):
    s = Station(port)
    print("ready", flush=True)
    s.until(
        "the vehicle's heartbeat",
        seconds,
        lambda: s.vehicle is not None and s.down_m is not None and s.alt_m is not None,
    )
    s.pump(1.5)  # the gate binds this station's address at its first heartbeat
    r = {"disarmed_at_start": s.armed is False, "start_down_m": s.down_m}
    r["takeoff_disarmed"] = s.command(mav.MAV_CMD_NAV_TAKEOFF, p7=NAN)
    r["arm"] = s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    s.until("armed", 5, lambda: s.armed)
    # A take-off to 16 m above where it stands (1 m below the scenario's take-off height, so
    # the mission begins just below the curve): param7 is an altitude above mean sea level.
    r["takeoff_to_amsl_m"] = s.alt_m + 16.0
    r["takeoff"] = s.command(mav.MAV_CMD_NAV_TAKEOFF, p7=r["takeoff_to_amsl_m"])
    start = s.down_m
    s.until("climbing 1 m", 10, lambda: s.down_m < start - 1.0)
    r["disarm_in_air"] = s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    s.until("the mission", 20, lambda: s.modes[-1] == "OFFBOARD")
    r["mission_down_m"] = s.down_m
    r["land"] = s.command(mav.MAV_CMD_NAV_LAND)
    s.until("disarmed after the landing", 30, lambda: s.armed is False)
    s.pump(1.5)
    r["end_down_m"] = s.down_m
    r["modes"] = s.modes
    r["armed_at_end"] = s.armed
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    try:
        r = fly(a.port, a.seconds)
    except Exception as e:  # noqa: BLE001 - one line for the test, whatever failed
        print(f"flight: error: {e}", flush=True)
        sys.exit(2)
    print("flight: " + json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
