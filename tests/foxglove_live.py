#!/usr/bin/env python3
"""A client of the Foxglove WebSocket protocol, as Foxglove's live view speaks it, against a
`--foxglove` launch. It offers the protocol under both its names, `foxglove.sdk.v1` (the name
the Foxglove SDK's server negotiates since the protocol moved into the SDK) and
`foxglove.websocket.v1` (the ws-protocol repository's name for the same messages), and speaks
`foxglove.websocket.v1`'s messages: JSON `serverInfo`, `advertise` (schemas inline),
`subscribe`; binary message data (opcode 1, subscription id u32, log time u64 ns, payload) and
time (opcode 2). Two kinds:

    foxglove_live.py read  ws://HOST:PORT OUT.json [--timeout S]
    foxglove_live.py stall ws://HOST:PORT OUT.json [--hold S]

`read` (the `websockets` package): takes `serverInfo` and the advertised channels, subscribes to
every channel, and reads until the server closes the connection (the end of the run) or the
timeout; writes to OUT.json the channels (id, topic, encoding, schema name and encoding), the
message count per topic, the `time` messages, and every `/tf` and `/pose` message as
`[log_time_ns, x, y, z, qx, qy, qz, qw]` (the timestamp inside the message too, which must
equal log_time).

`stall` (a bare socket, so that nothing reads for it): the WebSocket handshake, `serverInfo`
and `advertise` read, a subscription to every channel, then it never reads its socket again
(a receive buffer of 4 KiB, so the server's writes back up at once). It writes OUT.json (what
it subscribed to) right after subscribing, then holds the connection for --hold seconds
(default 60) without reading, and exits. The test stops it by pid.

Exit code 0 when the protocol went as expected; anything else is a message on stderr."""
import asyncio
import base64
import json
import os
import socket
import struct
import sys
import time
from urllib.parse import urlparse

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02


def fail(msg: str) -> None:
    sys.exit(f"foxglove_live.py: {msg}")


def pose_of(topic: str, msg: dict) -> tuple[dict, list[float]]:
    """The timestamp and [x, y, z, qx, qy, qz, qw] of a FrameTransform or PoseInFrame."""
    if topic == "/tf":
        t, r = msg["translation"], msg["rotation"]
    else:
        t, r = msg["pose"]["position"], msg["pose"]["orientation"]
    return msg["timestamp"], [t["x"], t["y"], t["z"], r["x"], r["y"], r["z"], r["w"]]


async def read(url: str, out: str, timeout: float) -> None:
    import websockets

    result = {"subprotocol": None, "server_info": None, "channels": [], "counts": {}, "poses": {"/tf": [], "/pose": []},
              "time_messages": 0, "last_time_ns": None, "closed": None}
    by_sub: dict[int, str] = {}
    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None,
                                  open_timeout=10) as ws:
        if ws.subprotocol not in SUBPROTOCOLS:
            fail(f"server chose subprotocol {ws.subprotocol!r}")
        result["subprotocol"] = ws.subprotocol
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    result["closed"] = "timeout"
                    break
                try:
                    frame = await asyncio.wait_for(ws.recv(), left)
                except asyncio.TimeoutError:
                    result["closed"] = "timeout"
                    break
                if isinstance(frame, str):
                    m = json.loads(frame)
                    op = m.get("op")
                    if op == "serverInfo":
                        result["server_info"] = m
                    elif op == "advertise":
                        subs = []
                        for ch in m["channels"]:
                            result["channels"].append({k: ch.get(k) for k in (
                                "id", "topic", "encoding", "schemaName", "schemaEncoding")})
                            if not ch.get("schema"):
                                fail(f"{ch['topic']}: advertised without its schema")
                            sub_id = len(by_sub) + 1
                            by_sub[sub_id] = ch["topic"]
                            subs.append({"id": sub_id, "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                op = frame[0]
                if op == OP_MESSAGE_DATA:
                    sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                    topic = by_sub.get(sub_id)
                    if topic is None:
                        fail(f"message for subscription {sub_id}, never made")
                    result["counts"][topic] = result["counts"].get(topic, 0) + 1
                    if topic in ("/tf", "/pose"):
                        stamp, pose = pose_of(topic, json.loads(frame[13:]))
                        if stamp["sec"] * 10**9 + stamp["nsec"] != log_time:
                            fail(f"{topic}: timestamp {stamp} is not its log_time {log_time}")
                        result["poses"][topic].append([log_time] + pose)
                elif op == OP_TIME:
                    result["time_messages"] += 1
                    (result["last_time_ns"],) = struct.unpack_from("<Q", frame, 1)
        except websockets.ConnectionClosed as e:
            result["closed"] = f"closed by the server ({e.rcvd.code if e.rcvd else 'no close frame'})"
    with open(out, "w") as f:
        json.dump(result, f)


def recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            fail("the server closed the connection during the handshake")
        data += chunk
    return data


def recv_frame(sock: socket.socket) -> tuple[int, bytes]:
    """One unmasked server frame: opcode, payload (no fragmentation at this size)."""
    b0, b1 = recv_exact(sock, 2)
    n = b1 & 0x7F
    if n == 126:
        (n,) = struct.unpack(">H", recv_exact(sock, 2))
    elif n == 127:
        (n,) = struct.unpack(">Q", recv_exact(sock, 8))
    return b0 & 0x0F, recv_exact(sock, n)


def send_text(sock: socket.socket, text: str) -> None:
    payload = text.encode()
    mask = os.urandom(4)
    head = bytes([0x81])
    n = len(payload)
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 65536:
        head += bytes([0x80 | 126]) + struct.pack(">H", n)
    else:
        head += bytes([0x80 | 127]) + struct.pack(">Q", n)
    sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))


def stall(url: str, out: str, hold: float) -> None:
    u = urlparse(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    # Before connect: the window the server may fill stays small.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(10)
    sock.connect((u.hostname, u.port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n"
                  ).encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += recv_exact(sock, 1)
    status = head.split(b"\r\n", 1)[0]
    if b" 101 " not in status:
        fail(f"handshake refused: {status!r}")
    channels = []
    while not channels:
        op, payload = recv_frame(sock)
        if op == 0x1:
            m = json.loads(payload)
            if m.get("op") == "advertise":
                channels = m["channels"]
    subs = [{"id": i + 1, "channelId": ch["id"]} for i, ch in enumerate(channels)]
    send_text(sock, json.dumps({"op": "subscribe", "subscriptions": subs}))
    with open(out, "w") as f:
        json.dump({"subscribed": [ch["topic"] for ch in channels]}, f)
    # Never read again: the server's queue for this client fills and drops.
    time.sleep(hold)
    sock.close()


def main() -> None:
    args = sys.argv[1:]
    opts = {}
    while len(args) > 3 and args[-2].startswith("--"):
        opts[args[-2]] = float(args[-1])
        args = args[:-2]
    if len(args) != 3 or args[0] not in ("read", "stall"):
        sys.exit(__doc__)
    kind, url, out = args
    if kind == "read":
        asyncio.run(read(url, out, opts.get("--timeout", 60.0)))
    else:
        stall(url, out, opts.get("--hold", 60.0))


if __name__ == "__main__":
    main()
