#!/usr/bin/env python3
"""gcs_gate: ground stations, the rightful one and others, try to change a running `igc-gcs`.

    python3 tests/gcs_gate.py --port PORT [--key FILE] [--system-id 1] [--seconds S]

Binds UDP 127.0.0.1:PORT (where `tools/launch ... --telemetry udpout:127.0.0.1:PORT` sends),
prints `ready` (flushed) and waits for the vehicle's heartbeat. Every sender below has a UDP
socket of its own (an address of its own); every answer comes back to PORT, where it is read
with pymavlink (the reference implementation), as is the vehicle's telemetry.

Without `--key` (signing off; the vehicle's `[gcs]` is the default 255/any):

- `intruder` (250/190) sends PARAM_SET k_v and COMMAND_LONG ARM;
- `gcs` (255/190) sends a heartbeat (which binds its address), then PARAM_SET and ARM;
- `spoofer` (255/190, the ground station's ids from another address) sends PARAM_SET and ARM.

With `--key FILE` (the vehicle's key file: 64 hex digits or a passphrase, as `igc-gcs` reads
it), from the ground station's socket and ids:

- `signed_heartbeat`: signed, binds the address;
- `unsigned`: PARAM_SET not signed; `wrong_key`: signed with another key;
- `signed`: signed with the key (the gate lets it through); `replay`: its very bytes again;
- `reader` (250/190, no key, another socket) reads k_v, and counts the vehicle's heartbeats
  it can decode without the key; `intruder` (250/190, unsigned) sends PARAM_SET.

With `--attack stitch` (signing off) instead: `forger` (the ground station's ids, another
socket) sends a PARAM_SET k_v cut before its last byte (its checksum's high byte chosen as
0xFD, the first byte of any MAVLink 2 frame); then `gcs` sends its heartbeat (which must
bind its address: it must not complete the forger's frame) and PARAM_SET k_v 8.

With `--attack types` (signing off): `gcs` sends its heartbeat, then sets as ground stations
send them that the vehicle must refuse with an answer or announce in full: k_v as INT32 6
(byte-wise in the float field), k_v of type 0 (not in the dialect), `jacobian_step_t` 1e-30
(applied: its announcement must carry the value), `v_r` -1 (refused: the text must carry the
value); then `PARAM_EXT_REQUEST_READ` and `PARAM_EXT_SET` of k_v. Each step records the
PARAM_VALUE (or PARAM_EXT_VALUE / PARAM_EXT_ACK) that answered and every STATUSTEXT.

With `--attack borrow --key FILE`: `gcs` sends its signed heartbeat; then twice an
`intruder` (250/190, no key, another socket) sends a frame flagged signed without its 13
signature bytes, and `gcs` a signed PARAM_SET right after it (k_v 8, then 7): both must be
applied and answered.

For each step it records the answers: the PARAM_VALUE of k_v, the COMMAND_ACK result, and the
STATUSTEXTs in between. It also checks every frame the vehicle sent: signed or not, and (with
the key) whether pymavlink accepts its signature. Prints one line `gate: {...}` (JSON), exits
0; errors: one line `gate: error: ...`, exit 2.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM


def key_of(path):
    """The key a key file stands for: 64 hex digits, else SHA-256 of the passphrase (MAVProxy)."""
    text = open(path).read().strip()
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def signing_timestamp():
    """Now in signing units: 10 us since 2015-01-01 UTC."""
    return int((time.time() - 1420070400) * 1e5)


class Sender:
    """A UDP socket of its own and a MAVLink encoder with ids (and a key when signing)."""

    def __init__(self, vehicle, system, component, key=None, link_id=1, sock=None):
        self.vehicle = vehicle
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if sock is None:
            self.sock.bind(("127.0.0.1", 0))
        self.mav = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_timestamp()
            self.mav.signing.sign_outgoing = True
        self.last = b""

    def send(self, msg):
        self.last = msg.pack(self.mav)
        self.sock.sendto(self.last, self.vehicle)
        return self.last

    def resend(self, data):
        self.sock.sendto(data, self.vehicle)


class Vehicle:
    """Everything the vehicle sends, read at PORT."""

    def __init__(self, port, key, system_id):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.system_id = system_id
        self.addr = None
        # Without a key: what any reader of the link decodes.
        self.plain = mav.MAVLink(None)
        self.plain.robust_parsing = True
        # With the key: pymavlink checks each signature (and rejects unsigned frames).
        self.keyed = None
        if key is not None:
            self.keyed = mav.MAVLink(None)
            self.keyed.signing.secret_key = key
            self.keyed.signing.sign_outgoing = False
        self.frames = 0
        self.signed = 0
        self.keyed_rejected = 0
        self.plain_heartbeats = 0

    def recv(self, timeout):
        """The messages of one datagram (empty on timeout)."""
        self.sock.settimeout(timeout)
        try:
            data, addr = self.sock.recvfrom(65536)
        except socket.timeout:
            return []
        self.addr = addr
        if data[:1] == b"\xfd":
            self.frames += 1
            if data[2] & 1:
                self.signed += 1
        if self.keyed is not None:
            try:
                self.keyed.parse_buffer(data)
            except mav.MAVError:
                self.keyed_rejected += 1
        try:
            msgs = self.plain.parse_buffer(data) or []
        except mav.MAVError:
            return []
        msgs = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.plain_heartbeats += sum(1 for m in msgs if m.get_type() == "HEARTBEAT")
        return msgs

    def wait_heartbeat(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for m in self.recv(0.5):
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.system_id:
                    return True
        return False

    def answers(self, want, timeout=3.0, linger=0.4):
        """Messages until one matches `want` (then `linger` s more): the step's answers."""
        got, end, found = [], time.monotonic() + timeout, None
        while time.monotonic() < end:
            for m in self.recv(0.1):
                got.append(m)
                if found is None and want(m):
                    found = m
                    end = time.monotonic() + linger
        return found, got


def record(found, got, what):
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT" and "refused" in m.text]
    rec = {"texts": texts}
    if what == "param":
        rec["param_value"] = None if found is None else found.param_value
    else:
        rec["ack"] = None if found is None else found.result
    return rec


def step(vehicle, sender, msg, what, sysid):
    sender.send(msg)
    return answer(vehicle, what, sysid)


def answer(vehicle, what, sysid):
    if what == "param":
        found, got = vehicle.answers(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "k_v"
        )
    else:
        found, got = vehicle.answers(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == ARM
        )
    return record(found, got, what)


# What the authorised ground station sets (a live change: in force, and in params.csv); the
# refused senders ask for 99.
APPLIED_K_V = 8.0


def param_set(sender, sysid, value):
    return sender.mav.param_set_encode(sysid, 1, b"k_v", value, mav.MAV_PARAM_TYPE_REAL32)


def arm(sender, sysid):
    return sender.mav.command_long_encode(sysid, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)


def heartbeat(sender):
    return sender.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def unsigned_run(vehicle, sysid):
    v = vehicle.addr
    out = {}
    intruder = Sender(v, 250, 190)
    out["intruder_set"] = step(vehicle, intruder, param_set(intruder, sysid, 99.0), "param", sysid)
    out["intruder_arm"] = step(vehicle, intruder, arm(intruder, sysid), "ack", sysid)
    gcs = Sender(v, 255, 190)
    gcs.send(heartbeat(gcs))
    time.sleep(0.2)
    out["gcs_set"] = step(vehicle, gcs, param_set(gcs, sysid, APPLIED_K_V), "param", sysid)
    out["gcs_arm"] = step(vehicle, gcs, arm(gcs, sysid), "ack", sysid)
    spoofer = Sender(v, 255, 190)
    out["spoofer_set"] = step(vehicle, spoofer, param_set(spoofer, sysid, 99.0), "param", sysid)
    out["spoofer_arm"] = step(vehicle, spoofer, arm(spoofer, sysid), "ack", sysid)
    return out


def signed_run(vehicle, sysid, key):
    v = vehicle.addr
    out = {}
    gcs = Sender(v, 255, 190, key=key, link_id=1)
    gcs.send(heartbeat(gcs))
    time.sleep(0.2)
    # The same socket (the bound address), not signed / signed with another key.
    plain = Sender(v, 255, 190, sock=gcs.sock)
    out["unsigned"] = step(vehicle, plain, param_set(plain, sysid, 99.0), "param", sysid)
    wrong = Sender(v, 255, 190, key=hashlib.sha256(b"guess").digest(), link_id=1, sock=gcs.sock)
    out["wrong_key"] = step(vehicle, wrong, param_set(wrong, sysid, 99.0), "param", sysid)
    out["signed"] = step(vehicle, gcs, param_set(gcs, sysid, APPLIED_K_V), "param", sysid)
    gcs.resend(gcs.last)
    out["replay"] = answer(vehicle, "param", sysid)
    reader = Sender(v, 250, 190)
    before = vehicle.plain_heartbeats
    reader.send(reader.mav.param_request_read_encode(sysid, 1, b"k_v", -1))
    found, got = vehicle.answers(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "k_v")
    out["reader"] = record(found, got, "param")
    # Heartbeats come at 1 Hz: wait for one more, decoded without the key.
    end = time.monotonic() + 3
    while vehicle.plain_heartbeats == before and time.monotonic() < end:
        vehicle.recv(0.2)
    out["reader"]["heartbeats_read"] = vehicle.plain_heartbeats - before
    out["intruder"] = step(vehicle, reader, param_set(reader, sysid, 99.0), "param", sysid)
    return out


def cut_param_set(sysid, value):
    """A PARAM_SET k_v from 255/190 (sequence 0) at a value near `value` whose frame ends in
    0xFD, without that last byte; and the value."""
    while True:
        m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        frame = m.param_set_encode(sysid, 1, b"k_v", value, mav.MAV_PARAM_TYPE_REAL32).pack(m)
        if frame[-1] == 0xFD:
            return frame[:-1], value
        value += 0.001


def flagged_signed_heartbeat(sender):
    """A heartbeat of `sender` with the signed flag set, its checksum fixed, no signature."""
    frame = bytearray(heartbeat(sender).pack(sender.mav))
    frame[2] |= 1
    crc = mavutil.x25crc(bytes(frame[1:-2]))
    crc.accumulate(bytes([mav.MAVLink_heartbeat_message.crc_extra]))
    frame[-2:] = crc.crc.to_bytes(2, "little")
    return bytes(frame)


def stitch_run(vehicle, sysid):
    v = vehicle.addr
    out = {}
    forger = Sender(v, 255, 190)
    cut, value = cut_param_set(sysid, 3.0)
    forger.sock.sendto(cut, v)
    out["forged_value"] = value
    time.sleep(0.05)
    gcs = Sender(v, 255, 190)
    gcs.send(heartbeat(gcs))
    out["gcs_address"] = "%s:%d" % gcs.sock.getsockname()
    # The forged value must not come back (nothing in force changed).
    found, got = vehicle.answers(
        lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "k_v", timeout=1.0
    )
    out["after_forgery"] = record(found, got, "param")
    out["gcs_set"] = step(vehicle, gcs, param_set(gcs, sysid, APPLIED_K_V), "param", sysid)
    return out


def borrow_run(vehicle, sysid, key):
    v = vehicle.addr
    out = {}
    gcs = Sender(v, 255, 190, key=key, link_id=1)
    gcs.send(heartbeat(gcs))
    time.sleep(0.2)
    intruder = Sender(v, 250, 190)
    for name, value in (("first", APPLIED_K_V), ("second", APPLIED_K_V - 1.0)):
        intruder.sock.sendto(flagged_signed_heartbeat(intruder), v)
        out[name] = step(vehicle, gcs, param_set(gcs, sysid, value), "param", sysid)
    return out


def types_run(vehicle, sysid):
    v = vehicle.addr
    out = {}
    gcs = Sender(v, 255, 190)
    gcs.send(heartbeat(gcs))
    time.sleep(0.2)

    def texts(got):
        return [m.text for m in got if m.get_type() == "STATUSTEXT"]

    def param_step(name, param_id, value, param_type):
        gcs.send(gcs.mav.param_set_encode(sysid, 1, param_id.encode(), value, param_type))
        found, got = vehicle.answers(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == param_id
        )
        out[name] = {
            "param_value": None if found is None else found.param_value,
            "param_type": None if found is None else found.param_type,
            "texts": texts(got),
        }

    int32_six = struct.unpack("<f", struct.pack("<i", 6))[0]
    param_step("int32", "k_v", int32_six, mav.MAV_PARAM_TYPE_INT32)
    param_step("type0", "k_v", 6.0, 0)
    param_step("tiny", "jacobian_step_t", 1e-30, mav.MAV_PARAM_TYPE_REAL32)
    param_step("negative", "v_r", -1.0, mav.MAV_PARAM_TYPE_REAL32)
    gcs.send(gcs.mav.param_ext_request_read_encode(sysid, 1, b"k_v", -1))
    found, got = vehicle.answers(
        lambda m: m.get_type() == "PARAM_EXT_VALUE" and m.param_id == "k_v"
    )
    out["ext_read"] = {"param_type": None if found is None else found.param_type}
    value = struct.pack("<f", 6.0).ljust(128, b"\0")
    gcs.send(
        gcs.mav.param_ext_set_encode(sysid, 1, b"k_v", value, mav.MAV_PARAM_EXT_TYPE_REAL32)
    )
    found, got = vehicle.answers(lambda m: m.get_type() == "PARAM_EXT_ACK")
    out["ext_set"] = {
        "param_result": None if found is None else found.param_result,
        "texts": texts(got),
    }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--key", default=None)
    ap.add_argument("--system-id", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--attack", choices=["stitch", "borrow", "types"], default=None)
    args = ap.parse_args(argv)
    try:
        key = None if args.key is None else key_of(args.key)
        vehicle = Vehicle(args.port, key, args.system_id)
    except OSError as e:
        print(f"gate: error: {e}", flush=True)
        return 2
    print("ready", flush=True)
    if not vehicle.wait_heartbeat(args.seconds):
        print("gate: error: no heartbeat from the vehicle", flush=True)
        return 2
    if args.attack == "stitch":
        out = stitch_run(vehicle, args.system_id)
    elif args.attack == "types":
        out = types_run(vehicle, args.system_id)
    elif args.attack == "borrow":
        out = borrow_run(vehicle, args.system_id, key)
    elif key is None:
        out = unsigned_run(vehicle, args.system_id)
    else:
        out = signed_run(vehicle, args.system_id, key)
    # The rest of what is on its way, for the frame counts.
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        vehicle.recv(0.1)
    out["vehicle"] = {
        "frames": vehicle.frames,
        "signed": vehicle.signed,
        "keyed_good": None if vehicle.keyed is None else vehicle.keyed.signing.goodsig_count,
        "keyed_rejected": vehicle.keyed_rejected,
    }
    print("gate: " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
