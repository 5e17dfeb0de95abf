#!/usr/bin/env python3
"""Checks the Foxglove scene of a run's `run.mcap` with readers this project did not write: the
`mcap` package reads the file, `jsonschema` validates every FrameTransform, PoseInFrame and
SceneUpdate message against Foxglove's JSON schema (the copy of the foxglove-sdk files the
recorder embeds, compared byte for byte with the file's schema records), and Foxglove's own
protobuf definitions (`foxglove-schemas-protobuf`) parse each message strictly (no unknown
field, every type right). Then against the run's `log.csv` and the scenario flown:

- one `/tf` and `/pose` per log row, at the row's plant time, with the row's position and
  attitude; the `r_star` and `field` arrows from the row's position to its `r*` and along `F`;
- `log_time` in plant time: epoch + t, the epoch in the `igc.run` metadata; the span of every
  channel's `log_time` is the flight's duration;
- the curve strip is the scenario's curve (its expressions evaluated here) at the message's
  time, re-sent every 0.1 s of plant time when the curve moves; each obstacle has the
  primitives of its shape at `position + velocity t`;
- the `scenario.toml` attachment is the file flown, byte for byte.

    check_foxglove.py RUN_DIR SCENARIO_FLOWN DURATION_S

Prints a JSON summary (counts) on success; exits non-zero naming the first failed check."""
import csv
import io
import json
import math
import sys
import tomllib
from pathlib import Path

import jsonschema
from google.protobuf import json_format
from mcap.reader import make_reader
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

ROOT = Path(__file__).resolve().parent.parent
SCHEMA_DIR = ROOT / "processes/recorder/schemas/foxglove"
PROTO = {"foxglove.FrameTransform": FrameTransform, "foxglove.PoseInFrame": PoseInFrame,
         "foxglove.SceneUpdate": SceneUpdate}
TOPIC_SCHEMA = {"/tf": "foxglove.FrameTransform", "/pose": "foxglove.PoseInFrame",
                "/scene/vectors": "foxglove.SceneUpdate", "/scene/curve": "foxglove.SceneUpdate",
                "/scene/obstacles": "foxglove.SceneUpdate"}


def fail(what: str) -> None:
    sys.exit(f"check_foxglove: {what}")


def close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def to_proto_json(value, descriptor):
    """Foxglove's JSON encoding writes times as {sec, nsec}; protobuf's JSON mapping wants
    RFC 3339 text for Timestamp and "S.NNNs" for Duration. Converts only those, guided by the
    message descriptor, so that everything else is parsed as written."""
    out = {}
    for key, v in value.items():
        field = descriptor.fields_by_name.get(key)
        if field is None or field.message_type is None:
            out[key] = v
            continue
        name = field.message_type.full_name
        if name == "google.protobuf.Timestamp":
            out[key] = f"{_rfc3339(v['sec'], v['nsec'])}"
        elif name == "google.protobuf.Duration":
            out[key] = f"{v['sec']}.{v['nsec']:09d}s"
        elif isinstance(v, list):
            out[key] = [to_proto_json(x, field.message_type) for x in v]
        else:
            out[key] = to_proto_json(v, field.message_type)
    return out


def _rfc3339(sec: int, nsec: int) -> str:
    import datetime
    d = datetime.datetime.fromtimestamp(sec, datetime.timezone.utc)
    return d.strftime("%Y-%m-%dT%H:%M:%S") + f".{nsec:09d}Z"


def rotate(q, v):
    """Rotates v by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    ux = (y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0])
    uux = (y * ux[2] - z * ux[1], z * ux[0] - x * ux[2], x * ux[1] - y * ux[0])
    return tuple(v[i] + 2 * w * ux[i] + 2 * uux[i] for i in range(3))


def quat_of_rotation_vector(r):
    angle = math.sqrt(sum(c * c for c in r))
    if angle == 0:
        return (0.0, 0.0, 0.0, 1.0)
    s = math.sin(angle / 2) / angle
    return (r[0] * s, r[1] * s, r[2] * s, math.cos(angle / 2))


def curve_at(spec, s: float, t: float):
    """The scenario's curve expressions, evaluated by Python (`^` is a power)."""
    env = {k: getattr(math, k) for k in ("sin", "cos", "tan", "exp", "sqrt", "atan2", "pi")}
    env.update({"PI": math.pi, "s": s, "t": t})
    return tuple(eval(spec[c].replace("^", "**"), {"__builtins__": {}}, env) for c in "xyz")


def vec(d):
    return (d["x"], d["y"], d["z"])


def main(run_dir: Path, flown: Path, duration: float) -> None:
    data = (run_dir / "run.mcap").read_bytes()
    flown_bytes = flown.read_bytes()
    scenario = tomllib.loads(flown_bytes.decode())
    with open(run_dir / "log.csv") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    if not rows:
        fail("log.csv has no rows")

    reader = make_reader(io.BytesIO(data))
    # Schemas: Foxglove's, byte for byte.
    validators = {}
    for name in PROTO:
        text = (SCHEMA_DIR / f"{name.split('.')[1]}.json").read_bytes()
        validators[name] = (text, jsonschema.Draft202012Validator(json.loads(text)))
    summary = reader.get_summary()
    for sid, schema in summary.schemas.items():
        if schema.name in validators:
            if schema.encoding != "jsonschema" or schema.data != validators[schema.name][0]:
                fail(f"schema {schema.name}: not Foxglove's JSON schema")

    # Attachment and metadata.
    attachments = list(reader.iter_attachments())
    scen = [a for a in attachments if a.name == "scenario.toml"]
    if len(scen) != 1 or scen[0].data != flown_bytes:
        fail(f"the scenario.toml attachment is not {flown} byte for byte")
    meta = {m.name: m.metadata for m in reader.iter_metadata()}
    if "igc.run" not in meta:
        fail("no igc.run metadata record")
    epoch = int(meta["igc.run"]["plant_time_epoch_ns"])

    by_topic = {}
    t_min, t_max = None, None
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        if message.log_time != message.publish_time:
            fail(f"{channel.topic}: publish_time {message.publish_time} != log_time")
        t_min = message.log_time if t_min is None else min(t_min, message.log_time)
        t_max = message.log_time if t_max is None else max(t_max, message.log_time)
        if channel.topic == "/flight":
            by_topic.setdefault("/flight", []).append((message.log_time, json.loads(message.data)))
            continue
        if channel.topic not in TOPIC_SCHEMA:
            continue
        if schema.name != TOPIC_SCHEMA[channel.topic] or channel.message_encoding != "json":
            fail(f"{channel.topic}: schema {schema.name}, encoding {channel.message_encoding}")
        msg = json.loads(message.data)
        err = next(validators[schema.name][1].iter_errors(msg), None)
        if err is not None:
            fail(f"{channel.topic} at {message.log_time}: {err.message} at {list(err.path)}")
        try:
            json_format.ParseDict(to_proto_json(msg, PROTO[schema.name].DESCRIPTOR),
                                  PROTO[schema.name]())
        except json_format.ParseError as e:
            fail(f"{channel.topic}: protobuf parse: {e}")
        by_topic.setdefault(channel.topic, []).append((message.log_time, msg))

    # The time span: plant time 0 to the end of the flight, in ns.
    if t_min != epoch:
        fail(f"first log_time {t_min} is not the epoch {epoch}")
    if abs((t_max - t_min) - round(duration * 1e9)) > 1:
        fail(f"log_time spans {(t_max - t_min) / 1e9} s, the flight {duration} s")

    # Poses: one per row, the row's.
    for topic in ("/tf", "/pose", "/scene/vectors"):
        if len(by_topic.get(topic, [])) != len(rows):
            fail(f"{topic}: {len(by_topic.get(topic, []))} messages, {len(rows)} log rows")
    for row, (lt, tf), (_, pose), (_, vectors) in zip(rows, by_topic["/tf"], by_topic["/pose"],
                                                    by_topic["/scene/vectors"]):
        if abs(lt - epoch - row["t"] * 1e9) > 1:
            fail(f"/tf at log_time {lt}: row t = {row['t']}")
        ts = tf["timestamp"]
        if ts["sec"] * 1_000_000_000 + ts["nsec"] != lt:
            fail(f"/tf timestamp {ts} is not its log_time {lt}")
        p = (row["px"], row["py"], row["pz"])
        q = (row["qx"], row["qy"], row["qz"], row["qw"])
        tr, rot = tf["translation"], tf["rotation"]
        if vec(tr) != p or (rot["x"], rot["y"], rot["z"], rot["w"]) != q:
            fail(f"/tf at t = {row['t']}: {tf} is not the row's pose {p} {q}")
        if tf["parent_frame_id"] != "world" or tf["child_frame_id"] != "body":
            fail(f"/tf frames {tf['parent_frame_id']} -> {tf['child_frame_id']}")
        pp = pose["pose"]
        if vec(pp["position"]) != p or tuple(pp["orientation"][k] for k in "xyzw") != q:
            fail(f"/pose at t = {row['t']} is not the row's pose")
        ents = {e["id"]: e for e in vectors["entities"]}
        for ent, want in (("r_star", tuple(row[f"rs{c}"] - p[i] for i, c in enumerate("xyz"))),
                          ("field", (row["Fx"], row["Fy"], row["Fz"]))):
            (a,) = ents[ent]["arrows"]
            o = a["pose"]["orientation"]
            length = a["shaft_length"] + a["head_length"]
            got = rotate((o["x"], o["y"], o["z"], o["w"]), (length, 0.0, 0.0))
            if vec(a["pose"]["position"]) != p or not all(close(g, w, 1e-9)
                                                          for g, w in zip(got, want)):
                fail(f"{ent} arrow at t = {row['t']}: {got}, the row's {want}")

    # The plotted values: the row's.
    flights = by_topic.get("/flight", [])
    if len(flights) != len(rows):
        fail(f"/flight: {len(flights)} messages, {len(rows)} log rows")
    for row, (_, fl) in zip(rows, flights):
        obs = row["obs_dist"] if math.isfinite(row["obs_dist"]) else None
        if (fl["t"], fl["dist"], fl["speed"], fl["obs_dist"]) != (row["t"], row["dist"],
                                                                 row["speed"], obs):
            fail(f"/flight {fl} is not the row at t = {row['t']}")

    # The curve: the scenario's, at the message's time.
    c = scenario["curve"]
    curves = by_topic["/scene/curve"]
    for lt, upd in curves:
        t = (lt - epoch) / 1e9
        (line,) = upd["entities"][0]["lines"]
        pts = line["points"]
        n = len(pts)
        for i in (0, n // 3, n - 1):
            s = c["s_min"] + (c["s_max"] - c["s_min"]) * i / (n - 1)
            want = curve_at(c, s, t)
            if not all(close(g, w, 1e-6) for g, w in zip(vec(pts[i]), want)):
                fail(f"curve point {i} at t = {t}: {vec(pts[i])}, the scenario's {want}")
    moving_curve = "t" in (c["x"] + c["y"] + c["z"]).replace("sqrt", "").replace("atan", "")
    row_span = rows[-1]["t"] - rows[0]["t"]
    expected = math.floor(row_span / (0.1 if moving_curve else 1.0) + 1e-6) + 1
    if len(curves) != expected:
        fail(f"{len(curves)} curve messages over {row_span} s, expected {expected}")

    # Obstacles: the primitives of each shape at position + velocity t.
    obstacles = scenario.get("obstacle", [])
    obs_msgs = by_topic.get("/scene/obstacles", [])
    if obstacles and not obs_msgs:
        fail("no /scene/obstacles messages")
    kinds = {"ball": ("spheres", 1), "cuboid": ("cubes", 1), "cylinder": ("cylinders", 1),
             "capsule": ("cylinders", 1), "convex_hull": ("triangles", 1),
             "tri_mesh": ("triangles", 1)}
    for lt, upd in obs_msgs:
        t = (lt - epoch) / 1e9
        ents = {e["id"]: e for e in upd["entities"]}
        for i, o in enumerate(obstacles):
            e = ents[f"obstacle/{i}"]
            shape = o["shape"]
            kind, count = kinds[shape["type"]]
            if len(e[kind]) != count:
                fail(f"obstacle {i} ({shape['type']}): {len(e[kind])} {kind}")
            prim = e[kind][0]
            v = o.get("velocity", [0.0] * 3)
            want = tuple(o["position"][k] + v[k] * t for k in range(3))
            if not all(close(g, w, 1e-9) for g, w in zip(vec(prim["pose"]["position"]), want)):
                fail(f"obstacle {i} at t = {t}: {vec(prim['pose']['position'])}, want {want}")
            if not any(o.get("angular_velocity", [0.0] * 3)):
                want_q = quat_of_rotation_vector(o.get("rotation", [0.0] * 3))
                got_q = tuple(prim["pose"]["orientation"][k] for k in "xyzw")
                if not all(close(g, w, 1e-9) for g, w in zip(got_q, want_q)):
                    fail(f"obstacle {i} orientation {got_q}, the scenario's {want_q}")
            size = vec(prim["size"]) if "size" in prim else None
            if shape["type"] == "ball" and size != (2 * shape["radius"],) * 3:
                fail(f"ball {i} size {size}")
            if shape["type"] == "cuboid" and size != tuple(2 * h for h in shape["half_extents"]):
                fail(f"cuboid {i} size {size}")
            if shape["type"] in ("cylinder", "capsule"):
                d, h = 2 * shape["radius"], 2 * shape["half_height"]
                if not all(close(g, w) for g, w in zip(size, (d, d, h))):
                    fail(f"{shape['type']} {i} size {size}")
            if shape["type"] == "capsule" and len(e["spheres"]) != 2:
                fail(f"capsule {i}: {len(e['spheres'])} end balls")
            if kind == "triangles" and (len(prim["points"]) % 3 or not prim["points"]):
                fail(f"obstacle {i}: {len(prim['points'])} triangle corners")
            if shape["type"] == "tri_mesh" and len(prim["points"]) != 3 * len(shape["triangles"]):
                fail(f"mesh {i}: {len(prim['points']) // 3} triangles")

    # The shipped layout shows what the file has: its 3D topics exist, its plots' fields too.
    layout = json.loads((ROOT / "docs/foxglove-layout.json").read_text())
    channels = {c.topic for c in summary.channels.values()}
    for panel_id, config in layout["configById"].items():
        for topic in config.get("topics", {}):
            if topic not in channels:
                fail(f"layout panel {panel_id} shows {topic}, not in the file")
        for path in config.get("paths", []):
            topic, field = path["value"].split(".", 1)
            if topic not in by_topic or field not in by_topic[topic][0][1]:
                fail(f"layout panel {panel_id} plots {path['value']}, not in the file")

    json.dump({"rows": len(rows), "epoch_ns": epoch, "span_ns": t_max - t_min,
               "counts": {k: len(v) for k, v in by_topic.items()},
               "run": meta["igc.run"].get("run")}, sys.stdout)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]))
