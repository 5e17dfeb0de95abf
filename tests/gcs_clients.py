#!/usr/bin/env python3
"""gcs_clients: real ground-station clients against `igc-gcs`, through a recording relay.

    python3 tests/gcs_clients.py --port PORT --out DIR [--seconds S] [--system-id 1]

Binds UDP 127.0.0.1:PORT (where `tools/launch ... --telemetry udpout:127.0.0.1:PORT` sends) and
prints `ready` (flushed). Every datagram from the vehicle is relayed to two clients, and every
datagram from a client back to the vehicle; both directions go, as received, into
`DIR/clients.tlog` (the tlog format: 8-byte big-endian microseconds, then the bytes).

- MAVSDK (the `mavsdk` package, its C++ library in the wheel) on `udpin://` reads version
  information, all parameters, in-air state, home, health and the flight mode, sets `k_v` to
  --set-k-v (a live change: the answer comes once it is in force), reads it back, and tries a
  negative `v_r` (refused by the scenario's rules, with the reason in a STATUSTEXT).
- pymavlink (MAVProxy's library: `mode_string_v10` is MAVProxy's mode name) waits for a
  heartbeat, fetches the parameter list, asks for the mission list, AUTOPILOT_VERSION, the home
  position, a time sync and an FTP file.

Both are the ground station the vehicle lets change it (system 255: MAVSDK with
QGroundControl's ids 255/190, pymavlink with MAVProxy's 255/230), through the one relay address.

At the end (after both clients are done, or S seconds) it reads the tlog back with pymavlink
and pairs every request of the clients addressed to the vehicle with its answer (see
`unanswered`), then prints one line `clients: {...}` (JSON) and exits 0. Errors: one line
`clients: error: ...`, exit 2.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import select  # noqa: E402
import socket  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402


def finite(v):
    """`v` with every NaN or infinity in it replaced by None (JSON has neither)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite(x) for x in v]
    return v


def udp(port=0):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.bind(("127.0.0.1", port))
    return s


class Relay(threading.Thread):
    """Vehicle <-> clients, every datagram written to a tlog."""

    def __init__(self, port, client_ports, tlog):
        super().__init__(daemon=True)
        self.vehicle_sock = udp(port)
        # One socket per client: the client's replies come back to it.
        self.client_socks = [(udp(), p) for p in client_ports]
        self.vehicle_addr = None
        self.tlog = open(tlog, "wb")
        self.lock = threading.Lock()
        self.stop = False

    def log(self, data):
        with self.lock:
            self.tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + data)

    def run(self):
        socks = [self.vehicle_sock] + [s for s, _ in self.client_socks]
        while not self.stop:
            r, _, _ = select.select(socks, [], [], 0.1)
            for s in r:
                data, addr = s.recvfrom(65536)
                self.log(data)
                if s is self.vehicle_sock:
                    self.vehicle_addr = addr
                    for cs, p in self.client_socks:
                        cs.sendto(data, ("127.0.0.1", p))
                elif self.vehicle_addr is not None:
                    self.vehicle_sock.sendto(data, self.vehicle_addr)
        with self.lock:
            self.tlog.close()


def free_port():
    s = udp()
    p = s.getsockname()[1]
    s.close()
    return p


def run_mavsdk(port, seconds, out, set_k_v):
    from mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    res = {}
    # QGroundControl's ids (255/190), the ground station the vehicle lets change it by default
    # (MAVSDK's own default is 245/190).
    sdk = Mavsdk(Configuration.create_manual(255, 190, True))
    res["connection"] = str(sdk.add_any_connection(f"udpin://127.0.0.1:{port}"))
    system = sdk.first_autopilot(seconds)
    if system is None:
        res["error"] = "no autopilot"
        out.update(mavsdk=res)
        return
    info, param, telemetry = Info(system), Param(system), Telemetry(system)
    end = time.monotonic() + seconds

    def until(what, get, ok):
        last = None
        while time.monotonic() < end:
            try:
                last = get()
                if ok(last):
                    return last
            except Exception as e:  # not received yet
                last = e
            time.sleep(0.2)
        res.setdefault("timeouts", []).append(f"{what}: {last}")
        return last

    v = until("version", info.get_version, lambda v: v is not None)
    if not isinstance(v, Exception) and v is not None:
        res["version"] = [v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch]
    ident = until("identification", info.get_identification, lambda i: i is not None)
    if not isinstance(ident, Exception) and ident is not None:
        res["hardware_uid"] = ident.hardware_uid
    allp = until("params", param.get_all_params, lambda p: len(p.float_params) > 0)
    if not isinstance(allp, Exception):
        res["params"] = {p.name: p.value for p in allp.float_params}
    try:
        res["k_v"] = param.get_param_float("k_v")
    except Exception as e:
        res["k_v_error"] = str(e)
    res["in_air"] = until("in_air", telemetry.in_air, bool)
    mode = until("flight_mode", telemetry.flight_mode, lambda m: m is not None and int(m) != 0)
    res["flight_mode"] = getattr(mode, "name", str(mode))
    home = until(
        "home",
        telemetry.home,
        lambda h: h is not None and math.isfinite(h.latitude_deg) and h.latitude_deg != 0,
    )
    if not isinstance(home, Exception) and home is not None:
        res["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
    h = until("health", telemetry.health, lambda h: h is not None and h.is_global_position_ok)
    if not isinstance(h, Exception) and h is not None:
        res["health"] = {k: v for k, v in vars(h).items() if isinstance(v, bool)}
    # MAVSDK gives NaN until GLOBAL_POSITION_INT has come.
    pos = until(
        "position",
        telemetry.position,
        lambda p: p is not None and math.isfinite(p.latitude_deg) and p.latitude_deg != 0,
    )
    if not isinstance(pos, Exception) and pos is not None:
        res["position"] = [pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m]
    # The estimator's ODOMETRY (the vehicle flies on its sensors): pose and its variances.
    odo = until("odometry", telemetry.odometry, lambda o: o is not None and o.time_usec > 0)
    if not isinstance(odo, Exception) and odo is not None:
        res["odometry"] = {
            "time_usec": odo.time_usec,
            "position_ned": [odo.position_body.x_m, odo.position_body.y_m, odo.position_body.z_m],
            "q": [odo.q.w, odo.q.x, odo.q.y, odo.q.z],
            "pose_covariance": [finite(v) for v in odo.pose_covariance.covariance_matrix],
        }
    time.sleep(2.0)  # into the flight
    try:
        param.set_param_float("k_v", set_k_v)
        res["set_k_v"] = "accepted"
        res["k_v_after"] = param.get_param_float("k_v")
    except Exception as e:
        res["set_k_v"] = f"refused: {e}"
    try:
        param.set_param_float("v_r", -1.0)
        res["set_v_r"] = "accepted"
    except Exception as e:
        res["set_v_r"] = f"refused: {e}"
    try:
        res["v_r_after"] = param.get_param_float("v_r")
    except Exception as e:
        res["v_r_after"] = f"error: {e}"
    out.update(mavsdk=res)


def run_pymavlink(port, seconds, out):
    res = {"requests": []}
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", dialect="common", source_system=255, source_component=230
    )
    end = time.monotonic() + seconds
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=seconds)
    if hb is None:
        res["error"] = "no heartbeat"
        out.update(pymavlink=res)
        return
    res["mode"] = mavutil.mode_string_v10(hb)
    res["autopilot"] = hb.autopilot
    sysid, compid = m.target_system, m.target_component

    def wait(types, cond=lambda _: True, timeout=5.0):
        t = time.monotonic() + timeout
        while time.monotonic() < min(t, end):
            msg = m.recv_match(type=types, blocking=True, timeout=0.2)
            if msg is not None and cond(msg):
                return msg
        return None

    # The parameter list.
    m.mav.param_request_list_send(sysid, compid)
    params, count = {}, None
    t = time.monotonic() + 10
    while time.monotonic() < t and (count is None or len(params) < count):
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if p is not None:
            params[p.param_id] = p.param_value
            count = p.param_count
    res["params"] = params
    res["param_count"] = count
    # The mode of later heartbeats too (the first may be READY, before the first state).
    modes = set()
    t = time.monotonic() + 3
    while time.monotonic() < t:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == sysid:
            modes.add(mavutil.mode_string_v10(hb))
    res["modes"] = sorted(modes)
    m.mav.mission_request_list_send(sysid, compid, mav.MAV_MISSION_TYPE_MISSION)
    c = wait("MISSION_COUNT")
    res["mission_count"] = None if c is None else c.count
    m.mav.command_long_send(sysid, compid, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    a = wait("COMMAND_ACK", lambda a: a.command == mav.MAV_CMD_REQUEST_MESSAGE)
    res["request_message_ack"] = None if a is None else a.result
    v = wait("AUTOPILOT_VERSION")
    res["flight_sw_version"] = None if v is None else v.flight_sw_version
    m.mav.command_long_send(sysid, compid, mav.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    h = wait("HOME_POSITION")
    res["home"] = None if h is None else [h.latitude, h.longitude, h.altitude]
    m.mav.command_long_send(sysid, compid, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    a = wait("COMMAND_ACK", lambda a: a.command == mav.MAV_CMD_COMPONENT_ARM_DISARM)
    res["arm_ack"] = None if a is None else a.result
    m.mav.timesync_send(0, 12345)
    ts = wait("TIMESYNC", lambda t: t.tc1 != 0 and t.ts1 == 12345)
    res["timesync"] = ts is not None
    payload = bytearray(251)
    payload[0:2] = (7).to_bytes(2, "little")
    payload[3] = 4  # OpenFileRO
    name = b"@PARAM/param.pck"
    payload[4] = len(name)
    payload[12 : 12 + len(name)] = name
    m.mav.file_transfer_protocol_send(0, sysid, compid, payload)
    f = wait("FILE_TRANSFER_PROTOCOL")
    res["ftp"] = None if f is None else list(f.payload[:6]) + [f.payload[12]]
    st = wait("NAMED_VALUE_INT", lambda n: n.name == "igc_mode")
    res["igc_mode"] = None if st is None else st.value
    e = wait("ESTIMATOR_STATUS")
    res["estimator_status"] = None if e is None else {
        "flags": e.flags,
        "ratios": [e.vel_ratio, e.pos_horiz_ratio, e.pos_vert_ratio, e.mag_ratio],
        "pos_horiz_accuracy": e.pos_horiz_accuracy,
        "pos_vert_accuracy": e.pos_vert_accuracy,
    }
    o = wait("ODOMETRY")
    res["odometry"] = None if o is None else {
        "frame_id": o.frame_id,
        "child_frame_id": o.child_frame_id,
        "estimator_type": o.estimator_type,
        "pose_covariance_diagonal": [finite(o.pose_covariance[i]) for i in (0, 6, 11, 15, 18, 20)],
    }
    out.update(pymavlink=res)


def request_key(msg):
    """What identifies the answer to a request (None: not a request this vehicle answers)."""
    t = msg.get_type()
    if t in ("COMMAND_LONG", "COMMAND_INT"):
        return ("COMMAND_ACK", msg.command)
    if t == "PARAM_REQUEST_LIST":
        return ("PARAM_VALUE", None)
    if t == "PARAM_REQUEST_READ":
        return ("PARAM_VALUE", msg.param_id if msg.param_index < 0 else msg.param_index)
    if t == "PARAM_SET":
        return ("PARAM_VALUE", msg.param_id)
    if t == "MISSION_REQUEST_LIST":
        return ("MISSION_COUNT", msg.mission_type)
    if t in ("MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST_INT", "MISSION_REQUEST"):
        return ("MISSION_ACK", msg.mission_type)
    if t == "FILE_TRANSFER_PROTOCOL":
        return ("FILE_TRANSFER_PROTOCOL", (int.from_bytes(bytes(msg.payload[0:2]), "little") + 1) & 0xFFFF)
    if t == "TIMESYNC" and msg.tc1 == 0:
        return ("TIMESYNC", msg.ts1)
    return None


def answers(msg, key):
    t, k = key
    if msg.get_type() != t:
        return False
    if t == "COMMAND_ACK":
        return msg.command == k
    if t == "PARAM_VALUE":
        return k is None or msg.param_id == k or msg.param_index == k
    if t in ("MISSION_COUNT", "MISSION_ACK"):
        return msg.mission_type == k
    if t == "FILE_TRANSFER_PROTOCOL":
        return int.from_bytes(bytes(msg.payload[0:2]), "little") == k
    if t == "TIMESYNC":
        return msg.ts1 == k and msg.tc1 != 0
    return False


def audit(tlog, vehicle_sys):
    """Pairs each client request for the vehicle with a later answer from it."""
    log = mavutil.mavlink_connection(tlog, dialect="common", notimestamps=False)
    pending, counted, kinds, statustexts = [], 0, {}, []
    vehicle_msgs = {}
    # Plant time (s) of the newest telemetry sample from the vehicle, and per PARAM_SET the
    # plant time seen when it was sent and when its PARAM_VALUE came.
    plant_t = None
    sets = []
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_type() == "BAD_DATA":
            continue
        src = msg.get_srcSystem()
        if src == vehicle_sys and msg.get_srcComponent() == 1:
            t = msg.get_type()
            vehicle_msgs[t] = vehicle_msgs.get(t, 0) + 1
            if t == "STATUSTEXT":
                statustexts.append(msg.text)
            if t == "ATTITUDE_QUATERNION":
                plant_t = msg.time_boot_ms / 1000.0
                for x in sets:
                    if x["answer_t"] is not None and x["after_answer_t"] is None:
                        x["after_answer_t"] = plant_t
            if t == "PARAM_VALUE":
                for x in sets:
                    if x["answer_t"] is None and x["name"] == msg.param_id:
                        x["answer_t"] = plant_t
                        x["answered_value"] = msg.param_value
            pending = [(k, d) for (k, d) in pending if not answers(msg, k)]
            continue
        key = request_key(msg)
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if key is None or ts not in (0, vehicle_sys) or tc not in (0, 1):
            continue
        counted += 1
        name = msg.get_type()
        if name == "PARAM_SET" and not any(
            x["name"] == msg.param_id and x["value"] == msg.param_value and x["answer_t"] is None
            for x in sets
        ):
            sets.append(
                {
                    "name": msg.param_id,
                    "value": msg.param_value,
                    "sent_t": plant_t,
                    "answer_t": None,
                    "after_answer_t": None,
                }
            )
        kinds[name] = kinds.get(name, 0) + 1
        pending.append((key, f"{name} from {src}/{msg.get_srcComponent()}: {msg.to_dict()}"))
    return {
        "requests": counted,
        "request_kinds": kinds,
        "unanswered": [d for _, d in pending],
        "vehicle_messages": vehicle_msgs,
        "statustexts": statustexts[:40],
        "param_sets": sets,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--system-id", type=int, default=1)
    ap.add_argument("--set-k-v", type=float, default=6.0)
    args = ap.parse_args(argv)
    try:
        sdk_port, pym_port = free_port(), free_port()
        tlog = os.path.join(args.out, "clients.tlog")
        relay = Relay(args.port, [sdk_port, pym_port], tlog)
    except OSError as e:
        print(f"clients: error: {e}", flush=True)
        return 2
    relay.start()
    print("ready", flush=True)
    out = {}
    threads = [
        threading.Thread(target=run_mavsdk, args=(sdk_port, args.seconds, out, args.set_k_v), daemon=True),
        threading.Thread(target=run_pymavlink, args=(pym_port, args.seconds, out), daemon=True),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(args.seconds + 30)
    # Answers to the last requests are still on their way.
    time.sleep(1.0)
    relay.stop = True
    relay.join(2)
    out["audit"] = audit(tlog, args.system_id)
    # Strict JSON for the test's reader: a value not received (NaN) is null.
    print("clients: " + json.dumps(finite(out), default=str), flush=True)
    os._exit(0)  # MAVSDK's threads do not end on their own


if __name__ == "__main__":
    sys.exit(main())
