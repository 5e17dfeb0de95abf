#!/usr/bin/env python3
"""rotorpy_px4: RotorPy's PX4 bridge as it ships, as the stack's simulator.

    .venv/bin/python tests/rotorpy_px4.py --scenario FILE --port PORT [--host 127.0.0.1]
        [--integrator RK45|Radau|...]

Constructs `rotorpy.vehicles.px4_multirotor.PX4Multirotor` with `px4_sihsim_quadx_params` and
only its constructor's arguments chosen: `mavlink_url = tcpin:HOST:PORT` (it listens, as PX4's
simulators do; the bridge connects), `autopilot_controller = True` (the stack's
HIL_ACTUATOR_CONTROLS fly it), `lockstep = True`, the scenario's start as `initial_state` (at
rest, level, nose east, rotors at hover speed) and `integrator_kwargs` (RK45: Radau, its
default, costs about 36 ms a step here, RK45 about 10 ms). Then it steps the vehicle at the
scenario's plant rate (`rates.plant_hz`) for the scenario's duration, one state more than the
steps (the state at t = duration, which the set takes as its last), and closes the link.

What RotorPy does on the link, read from its source (rotorpy 3.0.0): it waits for a HEARTBEAT
in its constructor; each step sends HIL_STATE_QUATERNION (body rates FLU, not MAVLink's FRD;
acceleration in mG FRD) and HIL_SENSOR (accelerometer and gyro FRD, fields_updated 7 | 56)
stamped with its own time from 0, as system 255 component 0 (pymavlink's defaults), then waits
up to 10 ms for a HIL_ACTUATOR_CONTROLS (rotor speed = control x rotor_speed_max) and steps with
the rotors stopped when none came.

Prints `rotorpy_px4: starting` (flushed) before it constructs the vehicle (the constructor
binds the port), then at exit one line `rotorpy_px4: summary {...}` (JSON: steps, the last
time, wall time, the lowest and highest altitude, the final position, how the run ended) and,
with --truth FILE, the true state at every step as CSV (t, px, py, pz in ENU m; qw, qx, qy, qz FLU body to ENU). Exit 0 when every
step ran (or the bridge ended the link at or after the duration), 1 otherwise, 2 on bad
arguments.
"""

import argparse
import json
import math
import sys
import time
import tomllib

import numpy as np


def fail(msg, code=2):
    print(f"rotorpy_px4: error: {msg}", file=sys.stderr, flush=True)
    sys.exit(code)


def load(path):
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    except tomllib.TOMLDecodeError as e:
        fail(f"{path}: {e}")
    rates = doc.get("rates", {})
    plant_hz = float(rates.get("plant_hz", 1000.0))
    duration = float(doc.get("duration", 0.0))
    position = doc.get("initial", {}).get("position")
    if not (plant_hz > 0 and duration > 0 and position and len(position) == 3):
        fail(f"{path}: needs duration > 0, rates.plant_hz > 0 and initial.position [x, y, z]")
    return plant_hz, duration, [float(v) for v in position]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--integrator", default="RK45")
    ap.add_argument("--truth")
    ap.add_argument("--seed", type=int, default=1, help="numpy's seed: RotorPy's IMU noise (default 1)")
    args = ap.parse_args()
    plant_hz, duration, position = load(args.scenario)
    # RotorPy draws its IMU noise from numpy's global generator: seeded, a lockstep flight is
    # the same flight every time.
    np.random.seed(args.seed)

    from rotorpy.vehicles.px4_multirotor import PX4Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    hover = math.sqrt(quad_params["mass"] * 9.81 / (quad_params["num_rotors"] * quad_params["k_eta"]))
    initial = {
        "x": np.array(position),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),  # scalar last: level, FLU x east
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(quad_params["num_rotors"], hover),
    }
    print("rotorpy_px4: starting", flush=True)
    vehicle = PX4Multirotor(
        quad_params,
        initial_state=initial,
        mavlink_url=f"tcpin:{args.host}:{args.port}",
        autopilot_controller=True,
        lockstep=True,
        integrator_kwargs={"method": args.integrator, "max_step": 0.01},
    )
    dt = 1.0 / plant_hz
    steps = round(duration * plant_hz)
    idle = {"cmd_motor_speeds": np.zeros(quad_params["num_rotors"])}  # unused: the autopilot flies
    state = initial
    truth = []
    started = time.monotonic()
    ended = "every step ran"
    k = 0
    z = [position[2], position[2]]
    try:
        for k in range(steps + 1):
            qx, qy, qz, qw = state["q"]  # scalar last, FLU body to ENU world
            truth.append((vehicle.t, *state["x"], qw, qx, qy, qz))
            state = vehicle.step(state, idle, dt)
            z = [min(z[0], state["x"][2]), max(z[1], state["x"][2])]
            if not all(np.isfinite(state["x"])):
                ended = "the state diverged"
                break
    except (OSError, ConnectionError) as e:
        ended = f"the bridge ended the link: {e}"
    wall = time.monotonic() - started
    vehicle.conn.close()
    if args.truth:
        with open(args.truth, "w") as f:
            f.write("t,px,py,pz,qw,qx,qy,qz\n")
            for row in truth:
                f.write(",".join(f"{v:.9g}" for v in row) + "\n")
    summary = {
        "steps": k + 1,
        "t_last": vehicle.t,
        "wall_s": wall,
        "z_min": z[0],
        "z_max": z[1],
        "final_position": [float(v) for v in state["x"]],
        "source_system": vehicle.conn.mav.srcSystem,
        "source_component": vehicle.conn.mav.srcComponent,
        "ended": ended,
    }
    print("rotorpy_px4: summary " + json.dumps(summary), flush=True)
    normal = ended == "every step ran" or (ended.startswith("the bridge") and vehicle.t >= duration - 0.5 * dt)
    sys.exit(0 if normal else 1)


if __name__ == "__main__":
    main()
