#!/usr/bin/env python3
"""mavsim: an external simulator peer for the MAVLink bridge (a stand-in for jMAVSim, Gazebo or a
real vehicle), built on pymavlink, with its own quadrotor model.

    python3 tests/mavsim.py --scenario FILE [--port 4560] [--host 127.0.0.1]
        [--clock lockstep|realtime] [--state odometry|hil_state_quaternion|both]
        [--stop-answering-at T] [--inject-faults] [--seed N] [--duration S]
        [--system-id 1] [--accept-timeout S] [--lag-model exact|held]
        [--truth FILE [--truth-every N]] [--px4-sim]
    python3 tests/mavsim.py --self-test

It LISTENS on TCP (as PX4's simulators do), prints `mavsim: listening on HOST:PORT` (flushed) when
ready, accepts one connection (the bridge), and exits 0 when the bridge disconnects or the run is
over. Errors are one line on stderr (`mavsim: error: ...`), exit code 2 (bad arguments, scenario, port, no connection within
--accept-timeout, default 60 s), 1 (the model diverged), 143 (SIGTERM; the summary is still
printed when a bridge was connected). At exit it prints
`mavsim: injected {...}` (with --inject-faults) and `mavsim: summary {...}`, one JSON line each,
and the wall time. MAVLink 2 only, dialect common; this peer is system 1 (--system-id), component
51.

Frames
------
MAVLink's: world NED (x north, y east, z down), body FRD (x forward, y right, z down). The model
is written and integrated in these frames. The stack's scenario is in its own frames, world ENU
(x east, y north, z up) and body FLU, and is converted once, at load:

    p_ned = (p_y, p_x, -p_z)            v_ned likewise; world forces/torques A_v, A_omega likewise
    q_ned_frd = q_T * q_enu_flu * q_B    q_T = (0, 1/sqrt2, 1/sqrt2, 0) (ENU -> NED, a half turn
                                         about (x+y)/sqrt2), q_B = (0, 1, 0, 0) (FRD -> FLU, a
                                         half turn about x); sign chosen so that w >= 0
    omega_frd = B R(q_enu_flu)^T omega_world_enu,   B = diag(1, -1, -1)
    J_frd = B J_flu B: diagonal unchanged, Jxy and Jxz change sign, Jyz does not

Model (the paper's eqs. 3-6, in NED/FRD, with the body-frame Euler equation instead of the
stack's world-frame J_w(o) form; the two are the same dynamics)
------------------------------------------------------------------------------------------
    p_dot = v
    v_dot = g e_down + (R(q) (0, 0, -T) + A_v) / m          thrust along -z_FRD
    q_dot = 1/2 q (x) (0, omega_b)                            omega_b body FRD
    J omega_b_dot = tau_b - omega_b x J omega_b + R(q)^T A_omega
RK4 at the plant dt (`rates.plant_hz`, default 1000 Hz, `rates.plant_substeps` RK4 sub-steps),
quaternion renormalised after every sub-step. Disturbances `[[disturbance]]` (world force A_v and
world torque A_omega, active on [t_start, t_end)) are evaluated at the start of each step and held
over it; A_omega is fixed in the world, so it is rotated into the body at every RK4 stage, while
the actuator torque is fixed in the body (as in core/src/plant.rs).

Actuation
---------
Rotor geometry read from the scenario as the stack reads it (core/src/rotors/geometry.rs): a
preset (`quad_plus`, the default: the paper's 1 +x, 2 +y, 3 -x, 4 -y in FLU; `quad_x`, PX4's
1 front right, 2 rear left, 3 front left, 4 rear right; `hex_x`, PX4's 1 right, 2 left, 3 front
left, 4 rear right, 5 front right, 6 rear left) with `arm_length` l and `yaw_moment_per_force` k,
or `[[vehicle.rotors.rotor]]` tables in PX4's CA_ROTORn convention (position_frd, axis_frd, km).
Per newton of rotor i along its unit axis a_i at p_i (FRD), the body gets the force a_i and the
moment p_i x a_i - km_i a_i (PX4's effectiveness with CT = 1; km > 0 counter-clockwise). For the
paper's layout in FRD: tau_frd = (l (f2 - f4), l (f1 - f3), -k (f1 - f2 + f3 - f4)). Rotors with
tilted axes also push the body sideways. The mixer (rate mode) is the pseudo-inverse of the 4 x n
matrix [thrust along -z; tau_frd].

Torque mode, HIL_ACTUATOR_CONTROLS: `hil.actuator_output` of the scenario says what the controls
are. `force_linear` (default): controls[i] = u_i for rotor i in output order, f_i = u_i *
force_max. `px4_normalized`: controls[j] is PX4's motor j + 1 (the output order for quad_x,
hex_x and rotor tables; for quad_plus PX4's Quadrotor + order 1 right, 2 left, 3 front, 4 rear),
u_j in [0, 1], and its force is PX4's thrust model f = force_max ((1 - fac) u + fac u^2),
fac = `hil.thrust_model_factor` (THR_MDL_FAC). Forces are clamped to
[force_min, force_max], then the first-order motor lag `time_constant` (tau_m) if non-zero, solved
exactly inside the step: f(s) = c + (f0 - c) exp(-s / tau_m) at each RK4 stage time s. (The
stack's plant applies the end-of-step lagged force over the whole step instead: a lead of at most
one step; `--lag-model held` does as the stack does, so that a flight can be compared with the
stack's in-process one to float32.) Without `[vehicle.rotors]` (the paper's ideal actuator) this peer uses a NOMINAL rotor
model, no limits and no lag: force_max = m g / 2 (hover at u_i = 0.5, as rate mode's 2 m g
full-scale thrust), arm_length = 1 m, yaw_moment_per_force = 1 m. Options --nominal-force-max,
--nominal-arm-length, --nominal-yaw-moment change it (the bridge must use the same numbers).

Rate mode, SET_ATTITUDE_TARGET (type_mask 128: attitude ignored): body_roll/pitch/yaw_rate in
rad/s FRD, thrust normalised: T = thrust * n * force_max with n rotors, else thrust * 2 m g. The
vehicle's own rate loop is the stack's model (core/src/plant.rs): at the start of each step it
asks for the feedback-linearised torque
    tau_b = J (omega_cmd - omega_b) / rate_time_constant + omega_b x J omega_b
held in the body over the step (so omega_b_dot = (omega_cmd - omega_b) / rate_time_constant at
the start of the step without disturbance; A_omega adds to it, the rate loop does not reject it).
With rotors, (T, tau_b) goes through the mixer (the inverse of the layout above), the force
limits and the lag; without, it is applied as is.

Before the first command every rotor command is 0 (motors off), in both modes.

Protocol (agreed with the bridge)
---------------------------------
Lockstep: on connection the state at t = 0 is sent; for each command whose time equals the
current state's time the model steps by dt and the next state is sent; commands with another time
are ignored and counted. HIL_ACTUATOR_CONTROLS matches on time_usec == the state's time_usec,
SET_ATTITUDE_TARGET on time_boot_ms == the state's time_usec // 1000. Heartbeats: one at
connection, then one before every state whose plant time is a whole second (every plant_hz
steps): plant time, not wall time, so runs are deterministic.
Realtime: the model steps at the plant rate on absolute wall-clock deadlines (select() sleeps to
the deadline while reading commands; nothing polls) with the latest command, whatever its time,
and every state is sent; heartbeat at 1 Hz wall time. Late steps are run at once (catching up)
and counted.

State out, every state (--state both: ODOMETRY then HIL_STATE_QUATERNION):
  time_usec = plant time in integer microseconds = floor(k * dt * 1e6 + 0.5) (Rust's round).
  ODOMETRY: frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD, x/y/z NED m,
    q = [w, x, y, z] rotating FRD body -> NED, vx/vy/vz in the BODY FRD frame m/s, rollspeed/
    pitchspeed/yawspeed body FRD rad/s, pose_covariance[0] = velocity_covariance[0] = NaN (unknown,
    the rest 0), reset_counter 0, estimator_type 0, quality 100. Full float32 precision.
  HIL_STATE_QUATERNION: attitude_quaternion FRD -> NED, body rates rad/s, and about home
    LAT0 = 47.397742 deg, LON0 = 8.545594 deg, ALT0 = 488.0 m, R = 6378137 m (flat earth):
        lat = round((LAT0 + degrees(north / R)) * 1e7)                    [degE7]
        lon = round((LON0 + degrees(east / (R * cos(radians(LAT0))))) * 1e7)  [degE7]
        alt = round((ALT0 - down) * 1000)                                  [mm]
      inverse: north = radians(lat * 1e-7 - LAT0) * R,
               east = radians(lon * 1e-7 - LON0) * R * cos(radians(LAT0)), down = ALT0 - alt / 1000
      (1e-7 deg is 1.11 cm north, 0.75 cm east); vx/vy/vz NED cm/s (round), ind/true_airspeed
      |v| cm/s, xacc/yacc/zacc = the specific force (what an accelerometer measures) in the body
      FRD frame in mG, 1 mG = 9.80665e-3 m/s^2 (hover: zacc = -1000 * g / 9.80665).

--truth FILE: the model's own position, world ENU (the stack's frame), m, as `x,y,z,t` rows
(a header, then every --truth-every states, default 10: the stack's log rows), for `igc field
--points FILE` to give the true |D| of a flight whose states the bridge filtered.

--alt-as-ned-z-mm: HIL_STATE_QUATERNION's alt is the model's NED z in mm, as jMAVSim sends it
(the ground reads 488 m below home, and the reading falls as the vehicle climbs): a state source
that looks valid and is wrong, the climb away of a lost flight.

--stop-answering-at T: from plant time T on nothing more is sent (no states, no heartbeats), the
connection stays open until the bridge disconnects or 10 s (wall) pass; exit 0.

--inject-faults: at plant times 20, 40, 60 and 80 % of the run, after the step and before the
regular state, it sends, in this order (each garbage chunk followed by 280 zero bytes so that no
parser, whether it drops a whole bad frame or resynchronises byte by byte, swallows the regular
state after it; 280 is the longest MAVLink 2 frame):
  random      64 random bytes (seeded by --seed; may contain 0xFD/0xFE start bytes)
  truncated   the first half of a valid ODOMETRY frame (a stream parser sees it, with the zero
              pad, as a frame with a bad checksum)
  bad_crc     a valid ODOMETRY frame with its checksum's high byte inverted
  wrong_system  a valid state from system id 99, time = last state + dt/2, position + 100 m north
  out_of_order  a valid state with time = last state - dt
  duplicate   the byte-identical frame(s) of the last state sent
  nan         a valid state, time = last state + dt/2, NaN position (HIL_STATE_QUATERNION: NaN
              attitude quaternion, as lat/lon/alt are integers)
The state kinds are sent in every --state format, so with `both` each counts 2 frames. A bridge
that wrongly answers one of them answers with a time that is not the current state's: that
command is ignored and counted here.

Exit lines (stdout, one JSON object each)
-----------------------------------------
`mavsim: injected {...}` (with --inject-faults): points, random_chunks, random_bytes, truncated,
bad_crc, wrong_system, out_of_order, duplicate, nan (frames), pad_bytes.
`mavsim: summary {...}`: steps (model steps taken), plant_time_s, states_sent (regular states;
with `both` each is two frames), heartbeats_sent, commands_received (HIL_ACTUATOR_CONTROLS and
SET_ATTITUDE_TARGET frames), commands_used (lockstep: the ones that stepped the model; realtime:
the ones taken as the latest), ignored {wrong_time, wrong_mode, wrong_target (SET_ATTITUDE_TARGET
target_system not 0 or ours), invalid (non-finite)} and their sum ignored_commands,
commands_after_end (answers to the last state), commands_with_lockstep_flag,
heartbeats_received, other_received, bad_data_received (what pymavlink's parser rejected),
late_steps and max_lateness_ms (realtime: steps run more than one dt after their deadline),
wall_s, cpu_s (this process), ended (why it stopped). Then one line with the wall time and the
real-time factor.
"""

import os

os.environ["MAVLINK20"] = "1"  # pymavlink sends MAVLink 1 unless told otherwise

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import random  # noqa: E402
import select  # noqa: E402
import signal  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402

try:
    from pymavlink.dialects.v20 import common as mavlink2
except ImportError as e:  # pragma: no cover
    sys.stderr.write(
        f"mavsim: error: pymavlink is missing ({e}); pip install -r tests/requirements.txt\n"
    )
    sys.exit(2)

COMPONENT_ID = 51
LAT0 = 47.397742
LON0 = 8.545594
ALT0 = 488.0
EARTH_R = 6378137.0
G0 = 9.80665  # m/s^2 per G, for the mG unit
PAD = bytes(280)
S2 = math.sqrt(0.5)


class ScenarioError(Exception):
    pass


# ----------------------------------------------------------------------------------------------
# Frames


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qnorm(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def rot(q):
    """Rotation matrix (rows) of a unit quaternion (w, x, y, z): v_world = R v_body."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def mat_vec(m, v):
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def mat_t_vec(m, v):
    return tuple(m[0][i] * v[0] + m[1][i] * v[1] + m[2][i] * v[2] for i in range(3))


Q_T = (0.0, S2, S2, 0.0)  # ENU -> NED
Q_B = (0.0, 1.0, 0.0, 0.0)  # FRD -> FLU (and FLU -> FRD)


def enu_to_ned(v):
    return (v[1], v[0], -v[2])


ned_to_enu = enu_to_ned  # the swap is its own inverse


def flu_to_frd(v):
    return (v[0], -v[1], -v[2])


frd_to_flu = flu_to_frd


def canonical(q):
    return q if q[0] >= 0 else tuple(-c for c in q)


def q_enu_flu_to_ned_frd(q):
    return canonical(qmul(qmul(Q_T, q), Q_B))


def q_ned_frd_to_enu_flu(q):
    return canonical(qmul(qmul(Q_T, q), Q_B))  # both factors are their own inverses (up to sign)


def geodetic(p_ned):
    """(lat degE7, lon degE7, alt mm) of a NED position about home (flat earth, see docstring)."""
    lat = LAT0 + math.degrees(p_ned[0] / EARTH_R)
    lon = LON0 + math.degrees(p_ned[1] / (EARTH_R * math.cos(math.radians(LAT0))))
    def i32(x):
        return max(-(2**31), min(2**31 - 1, math.floor(x + 0.5)))

    return (i32(lat * 1e7), i32(lon * 1e7), i32((ALT0 - p_ned[2]) * 1000.0))


def ned_from_geodetic(lat_e7, lon_e7, alt_mm):
    """The bridge's inverse of `geodetic`."""
    north = math.radians(lat_e7 * 1e-7 - LAT0) * EARTH_R
    east = math.radians(lon_e7 * 1e-7 - LON0) * EARTH_R * math.cos(math.radians(LAT0))
    return (north, east, ALT0 - alt_mm / 1000.0)


def time_usec(k, dt):
    return math.floor(k * dt * 1e6 + 0.5)


# ----------------------------------------------------------------------------------------------
# Scenario


def _get(table, key, default, path, file):
    if key not in table:
        if default is ScenarioError:
            raise ScenarioError(f"{file}: `{path}{key}`: missing")
        return default
    return table[key]


def _num(v, path, file, positive=False, non_negative=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{file}: `{path}`: must be a number, got {v!r}")
    v = float(v)
    if positive and not (math.isfinite(v) and v > 0):
        raise ScenarioError(f"{file}: `{path}`: must be positive and finite, got {v}")
    if non_negative and not (math.isfinite(v) and v >= 0):
        raise ScenarioError(f"{file}: `{path}`: must be non-negative and finite, got {v}")
    return v


def _vec(v, n, path, file):
    if not isinstance(v, list) or len(v) != n:
        raise ScenarioError(f"{file}: `{path}`: must be a list of {n} numbers, got {v!r}")
    return tuple(_num(c, path, file) for c in v)


def load_scenario(path):
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}")
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: {e}")
    return scenario_from_dict(doc, path)


def scenario_from_dict(doc, file="<scenario>"):
    """The keys this peer uses, with the defaults of core/src/spec.rs, in the STACK's frames."""
    veh = _get(doc, "vehicle", ScenarioError, "", file)
    rates = doc.get("rates", {})
    ctrl = doc.get("control", {})
    init = _get(doc, "initial", ScenarioError, "", file)
    s = {
        "duration": _num(_get(doc, "duration", ScenarioError, "", file), "duration", file, positive=True),
        "mass": _num(_get(veh, "mass", ScenarioError, "vehicle.", file), "vehicle.mass", file, positive=True),
        "inertia": _vec(_get(veh, "inertia", ScenarioError, "vehicle.", file), 3, "vehicle.inertia", file),
        "inertia_products": _vec(veh.get("inertia_products", [0, 0, 0]), 3, "vehicle.inertia_products", file),
        "g": _num(veh.get("g", 9.81), "vehicle.g", file, non_negative=True),
        "rate_time_constant": _num(
            veh.get("rate_time_constant", 0.02), "vehicle.rate_time_constant", file, positive=True
        ),
        "rotors": None,
        "plant_hz": _num(rates.get("plant_hz", 1000.0), "rates.plant_hz", file, positive=True),
        "plant_substeps": int(rates.get("plant_substeps", 1)),
        "mode": ctrl.get("mode", "torque"),
        "disturbances": [],
        "position": _vec(_get(init, "position", ScenarioError, "initial.", file), 3, "initial.position", file),
        "velocity": _vec(init.get("velocity", [0, 0, 0]), 3, "initial.velocity", file),
        "orientation": _vec(init.get("orientation", [1, 0, 0, 0]), 4, "initial.orientation", file),
        "omega_world": _vec(init.get("omega_world", [0, 0, 0]), 3, "initial.omega_world", file),
    }
    if s["mode"] not in ("torque", "rate"):
        raise ScenarioError(f"{file}: `control.mode`: must be \"torque\" or \"rate\", got {s['mode']!r}")
    if s["plant_substeps"] < 1:
        s["plant_substeps"] = 1
    for c in s["inertia"]:
        if not (math.isfinite(c) and c > 0):
            raise ScenarioError(f"{file}: `vehicle.inertia`: must be positive and finite, got {c}")
    if "rotors" in veh:
        r = veh["rotors"]
        p = "vehicle.rotors."
        s["rotors"] = {
            "force_min": _num(r.get("force_min", 0.0), p + "force_min", file),
            "force_max": _num(_get(r, "force_max", ScenarioError, p, file), p + "force_max", file, positive=True),
            "time_constant": _num(r.get("time_constant", 0.0), p + "time_constant", file, non_negative=True),
        }
        if "rotor" in r:
            # PX4's CA_ROTORn parameters, FRD body, in output order (core/src/spec.rs).
            for key in ("preset", "arm_length", "yaw_moment_per_force"):
                if key in r:
                    raise ScenarioError(f"{file}: `{p}{key}`: not with `rotor` tables")
            tables = r["rotor"]
            if not isinstance(tables, list) or not 4 <= len(tables) <= MAX_ROTORS:
                raise ScenarioError(f"{file}: `{p}rotor`: 4 to {MAX_ROTORS} tables, got {tables!r}")
            geometry = []
            for i, t in enumerate(tables):
                q = f"{p}rotor[{i}]."
                axis = _vec(t.get("axis_frd", [0.0, 0.0, -1.0]), 3, q + "axis_frd", file)
                n = math.sqrt(sum(c * c for c in axis))
                if not (math.isfinite(n) and n > 0):
                    raise ScenarioError(f"{file}: `{q}axis_frd`: must be a non-zero vector, got {axis}")
                geometry.append(
                    (
                        _vec(_get(t, "position_frd", ScenarioError, q, file), 3, q + "position_frd", file),
                        tuple(c / n for c in axis),
                        _num(_get(t, "km", ScenarioError, q, file), q + "km", file),
                    )
                )
            s["rotors"]["geometry"] = geometry
            s["rotors"]["preset"] = None
        else:
            preset = r.get("preset", "quad_plus")
            if preset not in PRESETS:
                raise ScenarioError(f"{file}: `{p}preset`: one of {', '.join(PRESETS)}, got {preset!r}")
            s["rotors"]["preset"] = preset
            s["rotors"]["arm_length"] = _num(_get(r, "arm_length", ScenarioError, p, file), p + "arm_length", file, positive=True)
            s["rotors"]["yaw_moment_per_force"] = _num(
                _get(r, "yaw_moment_per_force", ScenarioError, p, file), p + "yaw_moment_per_force", file, positive=True
            )
    hil = doc.get("hil", {})
    s["actuator_output"] = hil.get("actuator_output", "force_linear")
    if s["actuator_output"] not in ("force_linear", "px4_normalized"):
        raise ScenarioError(
            f"{file}: `hil.actuator_output`: must be \"force_linear\" or \"px4_normalized\", got {s['actuator_output']!r}"
        )
    fac = _num(hil.get("thrust_model_factor", 0.0), "hil.thrust_model_factor", file)
    if not 0.0 <= fac <= 1.0:
        raise ScenarioError(f"{file}: `hil.thrust_model_factor`: PX4's THR_MDL_FAC must be in [0, 1], got {fac}")
    s["thrust_model_factor"] = fac
    for i, d in enumerate(doc.get("disturbance", [])):
        p = f"disturbance[{i}]."
        s["disturbances"].append(
            (
                _num(_get(d, "t_start", ScenarioError, p, file), p + "t_start", file),
                _num(d.get("t_end", math.inf), p + "t_end", file),
                _vec(d.get("force", [0, 0, 0]), 3, p + "force", file),
                _vec(d.get("torque", [0, 0, 0]), 3, p + "torque", file),
            )
        )
    qn = math.sqrt(sum(c * c for c in s["orientation"]))
    if not (math.isfinite(qn) and abs(qn - 1.0) < 1e-6):
        raise ScenarioError(f"{file}: `initial.orientation`: must be a unit quaternion, norm {qn}")
    return s


# ----------------------------------------------------------------------------------------------
# Rotor geometry (core/src/rotors/geometry.rs, PX4's CA_ROTORn convention, FRD body)

MAX_ROTORS = 8
_C30 = math.cos(math.radians(30))
# Each preset's rotors in output order: (px, py) per metre of arm (FRD), spin seen from above
# ("ccw": KM = +k, "cw": KM = -k). quad_x and hex_x are PX4's own numbers and order.
PRESETS = {
    "quad_x": [((S2, S2), "ccw"), ((-S2, -S2), "ccw"), ((S2, -S2), "cw"), ((-S2, S2), "cw")],
    "quad_plus": [((1.0, 0.0), "cw"), ((0.0, -1.0), "ccw"), ((-1.0, 0.0), "cw"), ((0.0, 1.0), "ccw")],
    "hex_x": [
        ((0.0, 1.0), "cw"), ((0.0, -1.0), "ccw"), ((_C30, -0.5), "cw"),
        ((-_C30, 0.5), "ccw"), ((_C30, 0.5), "ccw"), ((-_C30, -0.5), "cw"),
    ],
}  # fmt: skip
# PX4's Quadrotor + numbers the paper's + layout 1 right, 2 left, 3 front, 4 rear: PX4 motor j
# is the stack's rotor PX4_ORDER_QUAD_PLUS[j] (core/src/rotors/geometry.rs, px4_motor_order).
PX4_ORDER_QUAD_PLUS = [3, 1, 0, 2]


def rotor_geometry(r):
    """[(position_frd, unit axis_frd, km)] of a rotor table (a preset or explicit rotors)."""
    if r.get("geometry") is not None:
        return list(r["geometry"])
    arm, k = r["arm_length"], r["yaw_moment_per_force"]
    return [
        ((arm * x, arm * y, 0.0), (0.0, 0.0, -1.0), k if spin == "ccw" else -k)
        for (x, y), spin in PRESETS[r.get("preset") or "quad_plus"]
    ]


def px4_motor_order(r):
    """PX4 motor j drives the stack's rotor order[j]."""
    n = len(rotor_geometry(r))
    if r.get("geometry") is None and (r.get("preset") or "quad_plus") == "quad_plus":
        return list(PX4_ORDER_QUAD_PLUS)
    return list(range(n))


def thrust_curve(u, fac):
    """PX4's THR_MDL_FAC thrust model: normalised thrust of a command u in [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return (1.0 - fac) * u + fac * u * u


def inv4(m):
    """Inverse of a 4x4 matrix (Gauss-Jordan with partial pivoting)."""
    n = 4
    a = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(m)]
    for c in range(n):
        piv = max(range(c, n), key=lambda r: abs(a[r][c]))
        if abs(a[piv][c]) < 1e-300:
            raise ScenarioError("rotor layout cannot command thrust, roll, pitch and yaw independently")
        a[c], a[piv] = a[piv], a[c]
        d = a[c][c]
        a[c] = [x / d for x in a[c]]
        for r in range(n):
            if r != c and a[r][c] != 0.0:
                f = a[r][c]
                a[r] = [x - f * y for x, y in zip(a[r], a[c])]
    return [row[n:] for row in a]


# ----------------------------------------------------------------------------------------------
# Model


def inv3(m):
    (a, b, c), (d, e, f), (g, h, i) = m
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if det == 0 or not math.isfinite(det):
        raise ScenarioError("vehicle inertia is singular")
    return (
        ((e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det),
        ((f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det),
        ((d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det),
    )


class Quad:
    """Quadrotor rigid body in NED/FRD. State: p, v (NED), q (FRD -> NED), w (body FRD), rotor
    forces f (N, actual, after the lag)."""

    def __init__(self, sc, nominal_force_max=None, nominal_arm=1.0, nominal_yaw=1.0):
        self.m = sc["mass"]
        self.g = sc["g"]
        xx, yy, zz = sc["inertia"]
        xy, xz, yz = sc["inertia_products"]
        # FRD = B FLU B, B = diag(1, -1, -1)
        self.J = ((xx, -xy, -xz), (-xy, yy, yz), (-xz, yz, zz))
        self.Ji = inv3(self.J)
        self.rate_tau = sc["rate_time_constant"]
        self.mode = sc["mode"]
        self.has_rotors = sc["rotors"] is not None
        if self.has_rotors:
            r = sc["rotors"]
            self.fmin, self.fmax, self.tau_m = r["force_min"], r["force_max"], r["time_constant"]
        else:
            r = {"arm_length": nominal_arm, "yaw_moment_per_force": nominal_yaw, "preset": "quad_plus"}
            self.fmin, self.fmax, self.tau_m = -math.inf, math.inf, 0.0
            self.fmax_nominal = nominal_force_max if nominal_force_max is not None else self.m * self.g / 2
        self.set_geometry(rotor_geometry(r))
        # HIL_ACTUATOR_CONTROLS: control j drives rotor order[j]; PX4's convention goes through
        # its thrust curve (THR_MDL_FAC), the default is linear in force.
        self.px4 = self.has_rotors and sc.get("actuator_output", "force_linear") == "px4_normalized"
        self.order = px4_motor_order(r) if self.px4 else list(range(self.n))
        self.fac = sc.get("thrust_model_factor", 0.0)
        self.dt = 1.0 / sc["plant_hz"]
        self.substeps = sc["plant_substeps"]
        self.dist = [(a, b, enu_to_ned(f), enu_to_ned(t)) for (a, b, f, t) in sc["disturbances"]]
        # Initial state, converted once from the stack's ENU/FLU.
        self.k_step = 0
        self.p = list(enu_to_ned(sc["position"]))
        self.v = list(enu_to_ned(sc["velocity"]))
        q_enu = qnorm(sc["orientation"])
        self.q = list(q_enu_flu_to_ned_frd(q_enu))
        self.w = list(flu_to_frd(mat_t_vec(rot(q_enu), sc["omega_world"])))
        self.f = [0.0] * self.n
        self.lag_held = False
        self.thrust = 0.0  # last applied, for the accelerometer
        self.lateral = (0.0, 0.0)
        self.a_v = (0.0, 0.0, 0.0)

    @property
    def t(self):
        return self.k_step * self.dt

    @property
    def force_scale(self):
        """N per unit of HIL_ACTUATOR_CONTROLS rotor command."""
        return self.fmax if self.has_rotors else self.fmax_nominal

    def disturbance(self, t):
        fx = fy = fz = mx = my = mz = 0.0
        for a, b, f, m in self.dist:
            if a <= t < b:
                fx += f[0]
                fy += f[1]
                fz += f[2]
                mx += m[0]
                my += m[1]
                mz += m[2]
        return (fx, fy, fz), (mx, my, mz)

    def set_geometry(self, geometry):
        """Rotors [(position_frd, unit axis_frd, km)]: per newton of each, the body force (FRD)
        and the moment p x a - km a (PX4's effectiveness with CT = 1; core/src/rotors)."""
        self.n = len(geometry)
        self.eff = []
        for (px, py, pz), (ax, ay, az), km in geometry:
            mx = py * az - pz * ay - km * ax
            my = pz * ax - px * az - km * ay
            mz = px * ay - py * ax - km * az
            self.eff.append((ax, ay, az, mx, my, mz))
        self.tilted = any(e[0] != 0.0 or e[1] != 0.0 for e in self.eff)
        # The mixer: pseudo-inverse A^T (A A^T)^-1 of A = [thrust along -z; tau_frd] (4 x n).
        a = [[-e[2] for e in self.eff]] + [[e[3 + i] for e in self.eff] for i in range(3)]
        aat = [[sum(x * y for x, y in zip(a[i], a[j])) for j in range(4)] for i in range(4)]
        inv = inv4(aat)
        self.mixer = [[sum(a[k][i] * inv[k][j] for k in range(4)) for j in range(4)] for i in range(self.n)]

    def mix(self, T, tx, ty, tz):
        """Rotor forces for a thrust and FRD torque (the layout's pseudo-inverse), before limits."""
        w = (T, tx, ty, tz)
        return [sum(m * x for m, x in zip(row, w)) for row in self.mixer]

    def wrench(self, f):
        """(T along -z_FRD, tau_frd x, y, z, and with tilted rotors the body force x, y FRD)."""
        T = tx = ty = tz = fx = fy = 0.0
        for (ax, ay, az, mx, my, mz), fi in zip(self.eff, f):
            T -= az * fi
            tx += mx * fi
            ty += my * fi
            tz += mz * fi
            fx += ax * fi
            fy += ay * fi
        if self.tilted:
            return (T, tx, ty, tz, fx, fy)
        return (T, tx, ty, tz)

    def forces_of_controls(self, u):
        """Rotor forces (N, output order) of HIL_ACTUATOR_CONTROLS controls."""
        s = self.force_scale
        f = [0.0] * self.n
        for j, i in enumerate(self.order):
            x = u[j] if j < len(u) else 0.0
            f[i] = thrust_curve(x, self.fac) * s if self.px4 else x * s
        return f

    def rate_torque(self, w_cmd):
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self.J
        wx, wy, wz = self.w
        tau = self.rate_tau
        ax, ay, az = (w_cmd[0] - wx) / tau, (w_cmd[1] - wy) / tau, (w_cmd[2] - wz) / tau
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j10 * wx + j11 * wy + j12 * wz
        hz = j20 * wx + j21 * wy + j22 * wz
        return (
            j00 * ax + j01 * ay + j02 * az + (wy * hz - wz * hy),
            j10 * ax + j11 * ay + j12 * az + (wz * hx - wx * hz),
            j20 * ax + j21 * ay + j22 * az + (wx * hy - wy * hx),
        )

    def step(self, cmd):
        """Advance by dt. cmd: ("torque", [u1..u4]) or ("rate", thrust_norm, (p, q, r) FRD) or None
        (motors off)."""
        wrench_fixed = None
        f_cmd = None
        if cmd is None:
            if self.has_rotors or self.mode == "torque":
                f_cmd = [0.0] * self.n
            else:
                wrench_fixed = (0.0, 0.0, 0.0, 0.0)
        elif cmd[0] == "torque":
            f_cmd = self.forces_of_controls(cmd[1])
        else:
            T = cmd[1] * (self.n * self.fmax if self.has_rotors else 2 * self.m * self.g)
            tx, ty, tz = self.rate_torque(cmd[2])
            if self.has_rotors:
                f_cmd = self.mix(T, tx, ty, tz)
            else:
                wrench_fixed = (T, tx, ty, tz)
        if f_cmd is not None:
            lo, hi = self.fmin, self.fmax
            f_cmd = [min(max(x, lo), hi) for x in f_cmd]
        F, M = self.disturbance(self.t)
        self.a_v = F
        n = self.substeps
        h = self.dt / n
        for _ in range(n):
            if wrench_fixed is not None:
                w0 = wh = w1 = wrench_fixed
            elif self.tau_m > 0 and self.lag_held:
                # --lag-model held: the stack's discretisation (core/src/plant.rs), the lag's
                # end-of-step force held over the whole step.
                a = 1.0 - math.exp(-h / self.tau_m)
                self.f = [x + a * (c - x) for x, c in zip(self.f, f_cmd)]
                w0 = wh = w1 = self.wrench(self.f)
            elif self.tau_m > 0:
                f0 = self.f
                e_half = math.exp(-h / 2 / self.tau_m)
                e_full = e_half * e_half
                fh = [c + (a - c) * e_half for a, c in zip(f0, f_cmd)]
                f1 = [c + (a - c) * e_full for a, c in zip(f0, f_cmd)]
                w0, wh, w1 = self.wrench(f0), self.wrench(fh), self.wrench(f1)
                self.f = f1
            else:
                self.f = list(f_cmd)
                w0 = wh = w1 = self.wrench(self.f)
            self._rk4(h, w0, wh, w1, F, M)
            self.thrust = w1[0]
            self.lateral = (w1[4], w1[5]) if len(w1) > 4 else (0.0, 0.0)
        self.k_step += 1

    def _rk4(self, h, w0, wh, w1, F, M):
        d = self._deriv
        px, py, pz = self.p
        vx, vy, vz = self.v
        qw, qx, qy, qz = self.q
        wx, wy, wz = self.w
        k1 = d(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, w0, F, M)
        a = h / 2
        k2 = d(
            vx + a * k1[3], vy + a * k1[4], vz + a * k1[5],
            qw + a * k1[6], qx + a * k1[7], qy + a * k1[8], qz + a * k1[9],
            wx + a * k1[10], wy + a * k1[11], wz + a * k1[12], wh, F, M,
        )  # fmt: skip
        k3 = d(
            vx + a * k2[3], vy + a * k2[4], vz + a * k2[5],
            qw + a * k2[6], qx + a * k2[7], qy + a * k2[8], qz + a * k2[9],
            wx + a * k2[10], wy + a * k2[11], wz + a * k2[12], wh, F, M,
        )  # fmt: skip
        k4 = d(
            vx + h * k3[3], vy + h * k3[4], vz + h * k3[5],
            qw + h * k3[6], qx + h * k3[7], qy + h * k3[8], qz + h * k3[9],
            wx + h * k3[10], wy + h * k3[11], wz + h * k3[12], w1, F, M,
        )  # fmt: skip
        c = h / 6
        x = [px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz]
        x = [x[i] + c * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(13)]
        n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        self.p = x[0:3]
        self.v = x[3:6]
        self.q = [x[6] / n, x[7] / n, x[8] / n, x[9] / n]
        self.w = x[10:13]

    def _deriv(self, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, wrench, F, M):
        T, tx, ty, tz = wrench[:4]
        m = self.m
        # Third column of R (body z in NED) and R^T M.
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        ax = (-T * r02 + F[0]) / m
        ay = (-T * r12 + F[1]) / m
        az = self.g + (-T * r22 + F[2]) / m
        if len(wrench) > 4:  # tilted rotors: a body force across z_FRD too
            bx, by = wrench[4], wrench[5]
            ax += (r00 * bx + r01 * by) / m
            ay += (r10 * bx + r11 * by) / m
            az += (r20 * bx + r21 * by) / m
        mx, my, mz = M
        tx += r00 * mx + r10 * my + r20 * mz
        ty += r01 * mx + r11 * my + r21 * mz
        tz += r02 * mx + r12 * my + r22 * mz
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self.J
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j10 * wx + j11 * wy + j12 * wz
        hz = j20 * wx + j21 * wy + j22 * wz
        ex = tx - (wy * hz - wz * hy)
        ey = ty - (wz * hx - wx * hz)
        ez = tz - (wx * hy - wy * hx)
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self.Ji
        return (
            vx, vy, vz, ax, ay, az,
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx),
            i00 * ex + i01 * ey + i02 * ez,
            i10 * ex + i11 * ey + i12 * ez,
            i20 * ex + i21 * ey + i22 * ez,
        )  # fmt: skip

    def body_velocity(self):
        return mat_t_vec(rot(self.q), self.v)

    def specific_force_body(self):
        """(thrust + A_v) / m in FRD: what an accelerometer measures, m/s^2."""
        fb = mat_t_vec(rot(self.q), self.a_v)
        lx, ly = self.lateral
        return ((fb[0] + lx) / self.m, (fb[1] + ly) / self.m, (fb[2] - self.thrust) / self.m)


# ----------------------------------------------------------------------------------------------
# The peer


class LinkClosed(Exception):
    pass


class ModelDiverged(Exception):
    pass


class Terminated(Exception):
    pass


def _on_sigterm(signum, frame):
    raise Terminated()


class Peer:
    def __init__(self, sc, args, listener):
        self.sc = sc
        self.args = args
        self.listener = listener
        self.model = Quad(
            sc,
            nominal_force_max=args.nominal_force_max,
            nominal_arm=args.nominal_arm_length,
            nominal_yaw=args.nominal_yaw_moment,
        )
        self.model.lag_held = getattr(args, "lag_model", "exact") == "held"
        self.mode = sc["mode"]
        self.dt = self.model.dt
        self.dt_us = max(1, time_usec(1, self.dt))
        duration = args.duration if args.duration is not None else sc["duration"]
        self.n_steps = max(0, math.floor(duration / self.dt + 0.5))
        self.stop_k = None
        if args.stop_answering_at is not None:
            self.stop_k = max(0, math.ceil(args.stop_answering_at / self.dt - 1e-9))
        self.mav = mavlink2.MAVLink(None, srcSystem=args.system_id, srcComponent=COMPONENT_ID)
        self.mav.robust_parsing = True
        self.mav99 = mavlink2.MAVLink(None, srcSystem=99, srcComponent=COMPONENT_ID)
        self.rng = random.Random(args.seed)
        self.inject_at = set()
        if args.inject_faults and self.n_steps >= 5:
            self.inject_at = {max(2, math.floor(self.n_steps * f)) for f in (0.2, 0.4, 0.6, 0.8)}
        self.injected = {
            "points": 0,
            "random_chunks": 0,
            "random_bytes": 0,
            "truncated": 0,
            "bad_crc": 0,
            "wrong_system": 0,
            "out_of_order": 0,
            "duplicate": 0,
            "nan": 0,
            "pad_bytes": 0,
        }
        self.stats = {
            "states_sent": 0,
            "heartbeats_sent": 0,
            "commands_received": 0,
            "commands_used": 0,
            "ignored": {"wrong_time": 0, "wrong_mode": 0, "wrong_target": 0, "invalid": 0},
            "commands_after_end": 0,
            "commands_with_lockstep_flag": 0,
            "heartbeats_received": 0,
            "other_received": 0,
            "interval_requests": 0,
            "bad_data_received": 0,
            "late_steps": 0,
            "max_lateness_ms": 0.0,
        }
        # --truth FILE: the model's own position (ENU, m) every --truth-every states, as
        # `igc field --points` reads it (x,y,z,t), to measure the true |D| behind a filter.
        self.truth = None
        self.truth_every = max(1, getattr(args, "truth_every", 10))
        # --px4-sim: stamps from the epoch, as jMAVSim's (2026-12-24 00:00 UTC).
        self.px4_sim = getattr(args, "px4_sim", False)
        self.epoch_us = 1_798_070_400_000_000 if self.px4_sim else 0
        if getattr(args, "truth", None):
            try:
                self.truth = open(args.truth, "w")
            except OSError as e:
                raise ScenarioError(f"{args.truth}: cannot write: {e.strerror}")
            self.truth.write("x,y,z,t\n")
        self.cmd = None
        self.last_state_frames = b""
        self.last_state_time = None
        self.sock = None
        self.out = bytearray()
        self.silent = False
        self.ended = None
        self.diverged = False
        self.terminated = False

    # -- output
    def _pack(self, msg, mav=None):
        mav = mav or self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return buf

    def heartbeat(self):
        self.out += self._pack(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
            )
        )
        self.stats["heartbeats_sent"] += 1

    def px4_extras(self, t_us):
        """--px4-sim: what a stock simulator sends besides the state (jMAVSim: SYSTEM_TIME,
        HIL_SENSOR with accelerometer and gyro, FRD)."""
        md = self.model
        sf = md.specific_force_body()
        return [
            mavlink2.MAVLink_system_time_message(t_us, (t_us - self.epoch_us) // 1000),
            mavlink2.MAVLink_hil_sensor_message(
                t_us, sf[0], sf[1], sf[2], md.w[0], md.w[1], md.w[2], 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, 25.0, 0b111111,
            )  # fmt: skip
        ]

    def await_interval_requests(self):
        """--px4-sim: no state until the bridge asks for it twice (MAV_CMD_SET_MESSAGE_INTERVAL;
        the first request is ignored, as a simulator that is not ready yet would), sensors
        meanwhile."""
        while self.stats["interval_requests"] < 2:
            self.out += b"".join(self._pack(m) for m in self.px4_extras(self.epoch_us))
            self.flush()
            r, _, _ = select.select([self.sock], [], [], 0.1)
            if r:
                for msg in self.receive(block=False):
                    self.classify(msg)

    def state_msgs(self, t_us, p=None, q=None):
        """The state messages of the current model state (optionally overridden fields)."""
        md = self.model
        p = md.p if p is None else p
        q_att = md.q if q is None else q
        out = []
        kind = self.args.state
        if kind in ("odometry", "both"):
            vb = md.body_velocity()
            cov = [math.nan] + [0.0] * 20
            out.append(
                mavlink2.MAVLink_odometry_message(
                    t_us, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
                    p[0], p[1], p[2], list(md.q) if q is None else list(q),
                    vb[0], vb[1], vb[2], md.w[0], md.w[1], md.w[2], cov, cov, 0, 0, 100,
                )  # fmt: skip
            )
        if kind in ("hil_state_quaternion", "both"):
            if all(math.isfinite(c) for c in p):
                lat, lon, alt = geodetic(p)
            else:
                lat, lon, alt = geodetic(md.p)
                q_att = [math.nan] * 4
            if self.args.alt_as_ned_z_mm:
                # jMAVSim's display-grade field: its NED z in mm, not the altitude above sea level.
                alt = max(-(2**31), min(2**31 - 1, math.floor(md.p[2] * 1000.0 + 0.5)))
            v = md.v
            sf = md.specific_force_body()
            speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)

            def i16(x):
                return max(-32768, min(32767, math.floor(x + 0.5)))

            def u16(x):
                return max(0, min(65535, math.floor(x + 0.5)))

            out.append(
                mavlink2.MAVLink_hil_state_quaternion_message(
                    t_us, list(q_att), md.w[0], md.w[1], md.w[2], lat, lon, alt,
                    i16(v[0] * 100), i16(v[1] * 100), i16(v[2] * 100),
                    u16(speed * 100), u16(speed * 100),
                    i16(sf[0] / G0 * 1000), i16(sf[1] / G0 * 1000), i16(sf[2] / G0 * 1000),
                )  # fmt: skip
            )
        return out

    def send_state(self):
        k = self.model.k_step
        if self.stop_k is not None and k >= self.stop_k:
            self.silent = True
            return False
        if self.args.clock == "lockstep" and self.sps and k % self.sps == 0 and k > 0:
            self.heartbeat()
        if k in self.inject_at:
            self.inject()
        md = self.model
        if not all(abs(c) < 1e30 for c in (*md.p, *md.v, *md.q, *md.w)):  # float32 range, NaN
            raise ModelDiverged(f"model state not finite (or past float32) at plant time {md.t:.6g} s (last command {self.cmd})")
        t_us = time_usec(k, self.dt) + self.epoch_us
        if self.truth is not None and k % self.truth_every == 0:
            n, e, d = md.p
            self.truth.write(f"{e!r},{n!r},{-d!r},{(t_us - self.epoch_us) * 1e-6!r}\n")
        frames = b"".join(self._pack(m) for m in self.state_msgs(t_us))
        if self.px4_sim:
            self.out += b"".join(self._pack(m) for m in self.px4_extras(t_us))
        self.out += frames
        self.last_state_frames = frames
        self.last_state_time = t_us
        self.stats["states_sent"] += 1
        self.flush()
        return True

    def flush(self):
        if self.out:
            try:
                self.sock.sendall(self.out)
            except OSError as e:
                raise LinkClosed(f"send failed: {e.strerror or e}")
            self.out = bytearray()

    def inject(self):
        inj = self.injected
        inj["points"] += 1
        n_formats = 2 if self.args.state == "both" else 1

        def pad():
            self.out += PAD
            inj["pad_bytes"] += len(PAD)

        # random bytes
        chunk = bytes(self.rng.randrange(256) for _ in range(64))
        self.out += chunk
        inj["random_chunks"] += 1
        inj["random_bytes"] += len(chunk)
        pad()
        md = self.model
        t_last = self.last_state_time if self.last_state_time is not None else 0
        odo = mavlink2.MAVLink_odometry_message(
            t_last, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
            md.p[0], md.p[1], md.p[2], list(md.q), 0, 0, 0, 0, 0, 0,
            [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20, 0, 0, 100,
        )  # fmt: skip
        # truncated
        frame = self._pack(odo)
        self.out += frame[: len(frame) // 2]
        inj["truncated"] += 1
        pad()
        # bad CRC
        frame = bytearray(self._pack(odo))
        frame[-1] ^= 0xFF
        self.out += frame
        inj["bad_crc"] += 1
        pad()
        half = max(1, self.dt_us // 2)
        # wrong system id
        p_off = [md.p[0] + 100.0, md.p[1], md.p[2]]
        for m in self.state_msgs(t_last + half, p=p_off):
            self.out += self._pack(m, self.mav99)
        inj["wrong_system"] += n_formats
        # out of order
        if t_last >= self.dt_us:
            for m in self.state_msgs(t_last - self.dt_us):
                self.out += self._pack(m)
            inj["out_of_order"] += n_formats
        # duplicate
        if self.last_state_frames:
            self.out += self.last_state_frames
            inj["duplicate"] += n_formats
        # NaN position
        for m in self.state_msgs(t_last + half, p=[math.nan] * 3):
            self.out += self._pack(m)
        inj["nan"] += n_formats

    # -- input
    def receive(self, block):
        """Reads what is there (blocking if asked); returns the parsed messages."""
        try:
            data = self.sock.recv(65536) if block else self._recv_nowait()
        except ConnectionResetError:
            data = b""
        except BlockingIOError:
            return []
        if not data:
            raise LinkClosed("bridge disconnected")
        msgs = self.mav.parse_buffer(data) or []
        return msgs

    def _recv_nowait(self):
        return self.sock.recv(65536, socket.MSG_DONTWAIT)

    def classify(self, msg):
        """Counts a message; returns a command tuple with its lockstep key, or None."""
        st = self.stats
        t = msg.get_type()
        if t == "BAD_DATA":
            st["bad_data_received"] += 1
            return None
        if t == "HEARTBEAT":
            st["heartbeats_received"] += 1
            return None
        if t == "HIL_ACTUATOR_CONTROLS":
            st["commands_received"] += 1
            if msg.flags & mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP:
                st["commands_with_lockstep_flag"] += 1
            if self.mode != "torque":
                st["ignored"]["wrong_mode"] += 1
                return None
            u = list(msg.controls[0 : self.model.n])
            if not all(math.isfinite(x) for x in u):
                st["ignored"]["invalid"] += 1
                return None
            return ("torque", u), ("us", msg.time_usec)
        if t == "SET_ATTITUDE_TARGET":
            st["commands_received"] += 1
            if self.mode != "rate":
                st["ignored"]["wrong_mode"] += 1
                return None
            if msg.target_system not in (0, self.args.system_id):
                st["ignored"]["wrong_target"] += 1
                return None
            vals = (msg.thrust, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
            if not all(math.isfinite(x) for x in vals):
                st["ignored"]["invalid"] += 1
                return None
            cmd = ("rate", msg.thrust, (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))
            return cmd, ("ms", msg.time_boot_ms)
        if t == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            st["interval_requests"] += 1
            return None
        st["other_received"] += 1
        return None

    def matches(self, key):
        t_us = time_usec(self.model.k_step, self.dt) + self.epoch_us
        unit, value = key
        return value == (t_us if unit == "us" else t_us // 1000)

    # -- runs
    def serve(self, conn):
        self.sock = conn
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sps = max(1, math.floor(1.0 / self.dt + 0.5))
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()
        try:
            if self.args.clock == "lockstep":
                self.run_lockstep()
            else:
                self.run_realtime()
            if self.silent:
                self.ended = f"stopped answering at plant time {self.model.t:.6g} s"
                self.wait_silent()
            else:
                self.ended = self.ended or "duration over"
                self.drain()
        except LinkClosed as e:
            self.ended = str(e)
        except ModelDiverged as e:
            self.ended = str(e)
            self.diverged = True
        except Terminated:
            self.ended = "terminated by SIGTERM"
            self.terminated = True
        self.wall = time.perf_counter() - self.wall0
        self.cpu = time.process_time() - self.cpu0

    def run_lockstep(self):
        self.heartbeat()
        if self.px4_sim:
            self.await_interval_requests()
        if not self.send_state():
            return
        while self.model.k_step < self.n_steps:
            for msg in self.receive(block=True):
                c = self.classify(msg)
                if c is None:
                    continue
                cmd, key = c
                if self.model.k_step >= self.n_steps:
                    self.stats["commands_after_end"] += 1
                    continue
                if not self.matches(key):
                    self.stats["ignored"]["wrong_time"] += 1
                    continue
                self.cmd = cmd
                self.stats["commands_used"] += 1
                self.model.step(cmd)
                if not self.send_state():
                    return

    def run_realtime(self):
        self.heartbeat()
        wall0 = time.monotonic()
        next_hb = wall0 + 1.0
        if not self.send_state():
            return
        while self.model.k_step < self.n_steps:
            deadline = wall0 + (self.model.k_step + 1) * self.dt
            now = time.monotonic()
            if now < deadline:
                r, _, _ = select.select([self.sock], [], [], deadline - now)
                if r:
                    for msg in self.receive(block=False):
                        c = self.classify(msg)
                        if c is not None:
                            self.cmd = c[0]
                            self.stats["commands_used"] += 1
                    continue
            else:
                late = (now - deadline) * 1e3
                if late > 1e3 * self.dt:
                    self.stats["late_steps"] += 1
                self.stats["max_lateness_ms"] = max(self.stats["max_lateness_ms"], late)
            self.model.step(self.cmd)
            if time.monotonic() >= next_hb and not (
                self.stop_k is not None and self.model.k_step >= self.stop_k
            ):
                self.heartbeat()
                next_hb += 1.0
            if not self.send_state():
                return

    def wait_silent(self):
        """Link-loss mode: read (and count) until the bridge disconnects or 10 s pass."""
        end = time.monotonic() + 10.0
        while True:
            left = end - time.monotonic()
            if left <= 0:
                self.ended += "; 10 s passed"
                return
            r, _, _ = select.select([self.sock], [], [], left)
            if r:
                try:
                    for msg in self.receive(block=False):
                        self.classify(msg)
                except LinkClosed:
                    self.ended += "; bridge disconnected"
                    return

    def drain(self):
        """After the last state: half-close, count what still comes, until EOF or 2 s."""
        try:
            self.sock.shutdown(socket.SHUT_WR)
        except OSError:
            return
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            r, _, _ = select.select([self.sock], [], [], max(0.0, end - time.monotonic()))
            if not r:
                continue
            try:
                for msg in self.receive(block=False):
                    if self.classify(msg) is not None:
                        self.stats["commands_after_end"] += 1
            except LinkClosed:
                return

    def summary(self):
        s = dict(self.stats)
        s.update(
            {
                "clock": self.args.clock,
                "mode": self.mode,
                "state": self.args.state,
                "steps": self.model.k_step,
                "plant_time_s": self.model.t,
                "wall_s": round(self.wall, 3),
                "cpu_s": round(self.cpu, 3),
                "ended": self.ended,
            }
        )
        s["ignored_commands"] = sum(s["ignored"].values())
        return s


def open_listener(host, port):
    try:
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind((host, port))
        ls.listen(1)
    except OSError as e:
        raise ScenarioError(f"cannot listen on {host}:{port}: {e.strerror or e}")
    return ls


def run(args, listener=None, out=sys.stdout):
    sc = load_scenario(args.scenario) if isinstance(args.scenario, str) else args.scenario
    if listener is None:
        listener = open_listener(args.host, args.port)
    host, port = listener.getsockname()[:2]
    peer = Peer(sc, args, listener)
    print(f"mavsim: listening on {host}:{port}", file=out, flush=True)
    listener.settimeout(args.accept_timeout)
    try:
        conn, addr = listener.accept()
    except socket.timeout:
        raise ScenarioError(f"no connection on {host}:{port} within {args.accept_timeout:g} s")
    finally:
        listener.close()
    conn.settimeout(None)
    print(f"mavsim: bridge connected from {addr[0]}:{addr[1]}", file=out, flush=True)
    try:
        peer.serve(conn)
    finally:
        conn.close()
    if peer.truth is not None:
        peer.truth.close()
    s = peer.summary()
    if args.inject_faults:
        print("mavsim: injected " + json.dumps(peer.injected), file=out, flush=True)
    print("mavsim: summary " + json.dumps(s), file=out, flush=True)
    rtf = s["plant_time_s"] / s["wall_s"] if s["wall_s"] > 0 else math.inf
    print(
        f"mavsim: {s['plant_time_s']:.3f} s simulated in {s['wall_s']:.2f} s wall ({rtf:.1f}x real time),"
        f" {s['cpu_s']:.2f} s cpu in this process",
        file=out,
        flush=True,
    )
    return peer


# ----------------------------------------------------------------------------------------------
# Self-test (no bridge needed): the model against closed forms, frames, and the protocol against
# a pymavlink client in a thread.


def _close(a, b, tol, what):
    a, b = list(a) if hasattr(a, "__iter__") else [a], list(b) if hasattr(b, "__iter__") else [b]
    err = max(abs(x - y) for x, y in zip(a, b))
    if not err <= tol:
        raise AssertionError(f"{what}: {a} vs {b} (error {err:.3g} > {tol:.3g})")


def _scenario(**kw):
    sc = {
        "duration": 1.0,
        "mass": 0.7,
        "inertia": (0.01, 0.01, 0.01),
        "inertia_products": (0.0, 0.0, 0.0),
        "g": 9.81,
        "rate_time_constant": 0.02,
        "rotors": None,
        "plant_hz": 1000.0,
        "plant_substeps": 1,
        "mode": "torque",
        "disturbances": [],
        "position": (0.0, 0.0, 0.0),
        "velocity": (0.0, 0.0, 0.0),
        "orientation": (1.0, 0.0, 0.0, 0.0),
        "omega_world": (0.0, 0.0, 0.0),
    }
    sc.update(kw)
    return sc


def test_hover():
    md = Quad(_scenario(position=(1.0, 2.0, 3.0)))
    for _ in range(1000):
        md.step(("torque", [0.5] * 4))  # nominal force_max = m g / 2
    _close(md.p, enu_to_ned((1.0, 2.0, 3.0)), 1e-12, "hover, ideal actuator")
    rotors = {"arm_length": 0.25, "yaw_moment_per_force": 0.016, "force_min": 0.0, "force_max": 6.0, "time_constant": 0.02}
    md = Quad(_scenario(rotors=rotors))
    u = 0.7 * 9.81 / 4 / 6.0
    md.f = [u * 6.0] * 4
    for _ in range(1000):
        md.step(("torque", [u] * 4))
    _close(md.p, (0, 0, 0), 1e-12, "hover, rotors with lag")
    md = Quad(_scenario(mode="rate", position=(0.0, 0.0, 5.0)))
    for _ in range(1000):
        md.step(("rate", 0.5, (0.0, 0.0, 0.0)))
    _close(md.p, (0, 0, -5.0), 1e-12, "hover, rate mode")


def test_free_fall():
    md = Quad(_scenario())
    for _ in range(2000):
        md.step(None)
    _close(md.p[2], 0.5 * 9.81 * 2.0**2, 1e-9, "free fall z_down = g t^2 / 2")
    _close(md.v[2], 9.81 * 2.0, 1e-9, "free fall v_down = g t")
    _close(md.specific_force_body(), (0, 0, 0), 1e-12, "free fall: accelerometer reads 0")


def test_yaw_torque_closed_form():
    # Isotropic J, constant body yaw torque tau about +z_FRD: w = tau t / J, psi = tau t^2 / (2 J).
    J, tau, t = 0.02, 0.004, 1.5
    md = Quad(_scenario(inertia=(J, J, J), mode="rate"))
    n = round(t / md.dt)
    for _ in range(n):
        md._rk4(md.dt, (0, 0, 0, tau), (0, 0, 0, tau), (0, 0, 0, tau), (0, 0, 0), (0, 0, 0))
        md.k_step += 1
    psi = tau * t * t / (2 * J)
    # Start: stack identity = NED yaw +90 deg (body x east); the yaw adds about z_FRD = down.
    q0 = q_enu_flu_to_ned_frd((1, 0, 0, 0))
    want = qmul(q0, (math.cos(psi / 2), 0, 0, math.sin(psi / 2)))
    _close(md.w, (0, 0, tau * t / J), 1e-12, "yaw rate tau t / J")
    _close(canonical(md.q), canonical(want), 1e-10, "yaw angle tau t^2 / (2 J)")
    # The same through the rotor mixer: f1 = f3 < f2 = f4 gives +tau about z_FRD (-z_FLU).
    rotors = {"arm_length": 0.25, "yaw_moment_per_force": 0.016, "force_min": -10.0, "force_max": 10.0, "time_constant": 0.0}
    md = Quad(_scenario(inertia=(J, J, J), rotors=rotors))
    d = tau / (4 * 0.016)
    f = [1.0 - d, 1.0 + d, 1.0 - d, 1.0 + d]
    for _ in range(n):
        md.step(("torque", [x / 10.0 for x in f]))
    _close(md.w, (0, 0, tau * t / J), 1e-12, "yaw rate through the rotor layout")
    _close(canonical(md.q), canonical(want), 1e-10, "yaw angle through the rotor layout")


def test_torque_free_conservation():
    sc = _scenario(inertia=(0.01, 0.02, 0.03), inertia_products=(0.001, -0.002, 0.0015), omega_world=(1.0, 0.1, 2.0))
    md = Quad(sc)
    md.mode = "rate"

    def momentum_energy():
        R = rot(md.q)
        hb = mat_vec(md.J, md.w)
        return mat_vec(R, hb), 0.5 * sum(a * b for a, b in zip(md.w, hb))

    l0, e0 = momentum_energy()
    for _ in range(5000):
        md._rk4(md.dt, (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0), (0, 0, 0))
    l1, e1 = momentum_energy()
    _close(l1, l0, 1e-9, "world angular momentum conserved")
    _close(e1, e0, 1e-9, "rotational energy conserved")


def test_rate_mode_and_disturbances():
    md = Quad(_scenario(mode="rate", inertia=(0.01, 0.02, 0.03)))
    for _ in range(20):
        md.step(("rate", 0.0, (0.0, 0.0, 1.0)))
    if abs(md.w[2] - (1 - math.exp(-1))) > 0.02:
        raise AssertionError(f"rate loop: w after one time constant {md.w[2]} vs {1 - math.exp(-1)}")
    # A_v world ENU (7, 0, 0) = 7 N east: NED east velocity 10 m/s after 1 s (m = 0.7).
    md = Quad(_scenario(disturbances=[(0.5, math.inf, (7.0, 0.0, 0.0), (0.0, 0.0, 0.0))]))
    for _ in range(1500):
        md.step(("torque", [0.5] * 4))
    _close(md.v, (0.0, 10.0, 0.0), 1e-9, "disturbance force A_v / m, world ENU -> NED")
    # A_omega world ENU (0, 0, 0.01) (up) on an isotropic body: rate about down is -0.01 t / J.
    md = Quad(_scenario(disturbances=[(0.0, math.inf, (0.0, 0.0, 0.0), (0.0, 0.0, 0.01))]))
    for _ in range(1000):
        md.step(("torque", [0.5] * 4))
    _close(md.w, (0.0, 0.0, -1.0), 1e-9, "disturbance torque A_omega, world frame")


def test_tilted_thrust_and_rotor_layout():
    # Stack attitude: rolled by 30 deg about FLU x (the vehicle faces east, so it leans towards
    # south: FLU z -> (0, -sin, cos) ENU). Thrust m g / cos holds the height and accelerates
    # south at g tan(30 deg): NED north velocity -g tan t.
    th = math.radians(30)
    q = (math.cos(th / 2), math.sin(th / 2), 0.0, 0.0)
    md = Quad(_scenario(orientation=q, inertia=(1e6, 1e6, 1e6)))
    u = 0.7 * 9.81 / math.cos(th) / 4 / md.force_scale
    for _ in range(1000):
        md.step(("torque", [u] * 4))
    _close(md.v, (-9.81 * math.tan(th), 0.0, 0.0), 1e-6, "tilted thrust: v_ned after 1 s")
    # Each rotor's effect, checked against the stack's FLU formulas (core/src/vehicle.rs):
    # isotropic J and a constant body torque: omega = tau t / J exactly.
    J, l, k = 0.02, 0.25, 0.016
    rotors = {"arm_length": l, "yaw_moment_per_force": k, "force_min": -10.0, "force_max": 10.0, "time_constant": 0.0}
    for f in ([1.0, 1.3, 1.0, 0.8], [0.9, 1.0, 1.4, 1.0], [1.2, 0.7, 1.1, 1.0]):
        md = Quad(_scenario(inertia=(J, J, J), rotors=rotors))
        for _ in range(100):
            md.step(("torque", [x / 10.0 for x in f]))
        f1, f2, f3, f4 = f
        tau_flu = (l * (f2 - f4), l * (f3 - f1), k * (f1 - f2 + f3 - f4))
        _close(frd_to_flu(md.w), [x * 0.1 / J for x in tau_flu], 1e-12, f"rotor layout, forces {f}")
        T, tx, ty, tz = md.wrench(f)
        _close(md.wrench(md.mix(T, tx, ty, tz)), (T, tx, ty, tz), 1e-12, "mixer inverts the layout")


def test_x_layouts_hexacopter_and_px4_commands():
    # Each preset's rotor 1 alone, hand-computed from PX4's convention (FRD, tau = p x a - KM a):
    # quad_x 1 front right CCW: (T, roll, pitch, yaw) = (1, -l/sqrt2, l/sqrt2, +k);
    # hex_x 1 right CW: (1, -l, 0, -k); quad_plus 1 front CW: (1, 0, l, -k).
    l, k = 0.17, 0.016
    for preset, want in (
        ("quad_x", (1.0, -l * S2, l * S2, k)),
        ("hex_x", (1.0, -l, 0.0, -k)),
        ("quad_plus", (1.0, 0.0, l, -k)),
    ):
        r = {"preset": preset, "arm_length": l, "yaw_moment_per_force": k, "force_min": 0.0, "force_max": 5.0, "time_constant": 0.0}
        md = Quad(_scenario(rotors=r))
        f = [0.0] * md.n
        f[0] = 1.0
        _close(md.wrench(f), want, 1e-15, f"{preset}: rotor 1")
        w = (7.0, 0.05, -0.03, 0.01)
        _close(md.wrench(md.mix(*w)), w, 1e-12, f"{preset}: the mixer inverts the layout")
    # Explicit rotor tables (a tilted one pushes sideways) read as the stack reads them.
    doc = tomllib.loads(
        "duration = 1.0\n[vehicle]\nmass = 1.0\ninertia = [0.01, 0.01, 0.02]\n[vehicle.rotors]\nforce_max = 6.0\n"
        + "".join(
            f"[[vehicle.rotors.rotor]]\nposition_frd = [{x}, {y}, 0.0]\naxis_frd = [{ax}, 0.0, -1.0]\nkm = {km}\n"
            for x, y, ax, km in ((0.2, 0.2, 0.0, 0.02), (-0.2, -0.2, 0.0, 0.02), (0.2, -0.2, 0.0, -0.02), (-0.2, 0.2, 0.1, -0.02))
        )
        + "[hil]\nactuator_output = \"px4_normalized\"\nthrust_model_factor = 1.0\n[initial]\nposition = [0, 0, 0]\n"
    )
    md = Quad(scenario_from_dict(doc))
    # Rotor 4 at (-0.2, 0.2, 0) along (0.1, 0, -1)/n, KM -0.02: p x a = (-0.2, -0.2, -0.02)/n,
    # -KM a = (0.002, 0, -0.02)/n.
    a = 1 / math.sqrt(1.01)
    want = (a, -0.198 * a, -0.2 * a, -0.04 * a, 0.1 * a, 0.0)
    _close(md.wrench([0, 0, 0, 1.0]), want, 1e-12, "tilted rotor table")
    # PX4's convention: fac = 1 is quadratic, control j drives PX4 motor j.
    _close(md.forces_of_controls([0.5, 1.0, 0.0, 2.0]), [1.5, 6.0, 0.0, 6.0], 1e-12, "px4_normalized, fac 1, clamped")
    # The paper's + in PX4's Quadrotor + order (1 right, 2 left, 3 front, 4 rear), fac 0.
    sc = _scenario(rotors={"arm_length": l, "yaw_moment_per_force": k, "force_min": 0.0, "force_max": 4.0, "time_constant": 0.0})
    sc.update(actuator_output="px4_normalized", thrust_model_factor=0.0)
    md = Quad(sc)
    _close(md.forces_of_controls([0.25, 0.5, 0.75, 1.0]), [3.0, 2.0, 4.0, 1.0], 1e-12, "quad_plus in PX4's order")
    sc.update(actuator_output="force_linear")
    _close(Quad(sc).forces_of_controls([0.25, 0.5, 0.75, 1.0]), [1.0, 2.0, 3.0, 4.0], 1e-12, "force_linear")
    doc["hil"]["thrust_model_factor"] = 1.5
    try:
        scenario_from_dict(doc, "x.toml")
    except ScenarioError as e:
        if "hil.thrust_model_factor" not in str(e) or "x.toml" not in str(e):
            raise AssertionError(f"bad THR_MDL_FAC error: {e}")
    else:
        raise AssertionError("THR_MDL_FAC 1.5 accepted")


def test_world_torque_changes_world_momentum():
    # Any inertia, any motion: d/dt (R J omega_b) = A_omega (world), so L(t) = L0 + A_omega t.
    sc = _scenario(
        inertia=(0.01, 0.02, 0.03), inertia_products=(0.001, -0.002, 0.0015), omega_world=(1.0, 0.1, 2.0),
        orientation=qnorm((0.9, 0.2, -0.3, 0.1)), disturbances=[(0.0, math.inf, (0.0, 0.0, 0.0), (0.01, -0.02, 0.005))],
        mode="rate",
    )  # fmt: skip
    md = Quad(sc)

    def momentum():
        return mat_vec(rot(md.q), mat_vec(md.J, md.w))

    l0 = momentum()
    F, M = md.disturbance(0.0)
    for _ in range(3000):
        md._rk4(md.dt, (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), F, M)
    want = [a + 3.0 * b for a, b in zip(l0, enu_to_ned((0.01, -0.02, 0.005)))]
    _close(momentum(), want, 1e-9, "world momentum under a world torque")


def test_frames():
    rng = random.Random(1)
    for _ in range(200):
        q = qnorm([rng.gauss(0, 1) for _ in range(4)])
        v = [rng.uniform(-5, 5) for _ in range(3)]
        qn = q_enu_flu_to_ned_frd(q)
        # R_ned_frd v_frd == T R_enu_flu B v_frd
        lhs = mat_vec(rot(qn), v)
        rhs = enu_to_ned(mat_vec(rot(q), frd_to_flu(v)))
        _close(lhs, rhs, 1e-12, "quaternion conversion against the frame matrices")
        _close(canonical(q_ned_frd_to_enu_flu(qn)), canonical(q), 1e-12, "quaternion round trip")
        _close(ned_to_enu(enu_to_ned(v)), v, 0, "position round trip")
        _close(frd_to_flu(flu_to_frd(v)), v, 0, "body vector round trip")
        # Angular velocity: world ENU -> body FRD, then back through the NED attitude.
        md = Quad(_scenario(orientation=q, omega_world=v))
        back = ned_to_enu(mat_vec(rot(md.q), md.w))
        _close(back, v, 1e-12, "omega_world ENU -> body FRD -> world")
        # Inertia with products: the world angular momentum is the stack's, in NED.
        j = [rng.uniform(0.5, 1.0) for _ in range(3)]
        jp = [rng.uniform(-0.1, 0.1) for _ in range(3)]
        md = Quad(_scenario(orientation=q, omega_world=v, inertia=tuple(j), inertia_products=tuple(jp)))
        j_flu = ((j[0], jp[0], jp[1]), (jp[0], j[1], jp[2]), (jp[1], jp[2], j[2]))
        l_enu = mat_vec(rot(q), mat_vec(j_flu, mat_t_vec(rot(q), v)))
        l_ned = mat_vec(rot(md.q), mat_vec(md.J, md.w))
        _close(l_ned, enu_to_ned(l_enu), 1e-12, "inertia products FLU -> FRD")
    # Named directions: stack identity attitude faces east (NED yaw +90 deg), body up = -z_FRD.
    q = q_enu_flu_to_ned_frd((1, 0, 0, 0))
    _close(mat_vec(rot(q), (1, 0, 0)), (0, 1, 0), 1e-15, "FLU x (east) is NED east")
    _close(mat_vec(rot(q), (0, 0, -1)), (0, 0, -1), 1e-15, "FRD -z is up")
    # Geodetic encoding and the bridge's inverse: within half a unit of the integers.
    for _ in range(200):
        p = [rng.uniform(-200, 200) for _ in range(3)]
        back = ned_from_geodetic(*geodetic(p))
        _close(back[0:2], p[0:2], 0.0056, "lat/lon round trip (1e-7 deg is 1.11 cm)")
        _close(back[2], p[2], 0.0005 + 1e-9, "alt round trip (mm)")


def _client_loop(port, answer, on_state, stop_after=None, read_timeout=5.0):
    """A minimal bridge: connects, answers every regular state with `answer(msg)`."""
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    mav.robust_parsing = True
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    s.settimeout(read_timeout)
    bad = 0
    last_t = -1
    try:
        while True:
            try:
                data = s.recv(65536)
            except socket.timeout:
                break
            if not data:
                break
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    bad += 1
                    continue
                if m.get_type() not in ("ODOMETRY", "HIL_STATE_QUATERNION"):
                    continue
                if m.get_srcSystem() != 1:
                    continue
                t = m.time_usec
                fin = all(math.isfinite(c) for c in (m.x, m.y, m.z)) if m.get_type() == "ODOMETRY" else all(
                    math.isfinite(c) for c in m.attitude_quaternion
                )
                if not fin or t < last_t:
                    continue
                on_state(m)
                if m.get_type() == "ODOMETRY" and t > last_t:
                    last_t = t
                    reply = answer(m)
                    if reply is not None:
                        s.sendall(reply.pack(mav))
                        mav.seq = (mav.seq + 1) % 256
                    if stop_after is not None and t >= stop_after:
                        return bad
    finally:
        s.close()
    return bad


def _args(**kw):
    a = argparse.Namespace(
        scenario=None, port=0, host="127.0.0.1", clock="lockstep", state="both", stop_answering_at=None,
        inject_faults=False, seed=1, duration=None, system_id=1, accept_timeout=10.0,
        nominal_force_max=None, nominal_arm_length=1.0, nominal_yaw_moment=1.0, alt_as_ned_z_mm=False,
    )  # fmt: skip
    for k, v in kw.items():
        setattr(a, k, v)
    return a


def _serve_in_thread(args):
    ls = open_listener("127.0.0.1", 0)
    port = ls.getsockname()[1]
    box = {}

    class Sink:
        lines = []

        def write(self, s):
            self.lines.append(s)

        def flush(self):
            pass

    def target():
        try:
            box["peer"] = run(args, listener=ls, out=Sink())
        except Exception as e:  # reported by the caller
            box["error"] = e

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return port, th, box


def test_protocol_lockstep_with_faults():
    sc = _scenario(duration=0.5, position=(1.0, 2.0, 3.0))
    args = _args(scenario=sc, inject_faults=True)
    port, th, box = _serve_in_thread(args)
    seen = {"ODOMETRY": [], "HIL_STATE_QUATERNION": []}
    hover = [0.5] * 4

    def answer(m):
        if m.time_usec == 100000:  # one wrong-time command first: ignored and counted
            s = mavlink2.MAVLink_hil_actuator_controls_message(m.time_usec + 1, hover + [0.0] * 12, 0, 1)
            return _Two(s, mavlink2.MAVLink_hil_actuator_controls_message(m.time_usec, hover + [0.0] * 12, 0, 1))
        return mavlink2.MAVLink_hil_actuator_controls_message(m.time_usec, hover + [0.0] * 12, 0, 1)

    def on_state(m):
        seen[m.get_type()].append(m)

    bad = _client_loop(port, answer, on_state)
    th.join(10)
    if "error" in box:
        raise box["error"]
    peer = box["peer"]
    st = peer.summary()
    n = 500
    times = [m.time_usec for m in seen["ODOMETRY"]]
    # Regular states plus the duplicates (same time as the last, passing the client's t >= last).
    regular = sorted(set(times))
    if regular != [k * 1000 for k in range(n + 1)]:
        raise AssertionError(f"regular state times: {len(regular)} distinct, first {regular[:3]}, last {regular[-3:]}")
    if st["steps"] != n or st["commands_used"] != n or st["ignored"]["wrong_time"] != 1:
        raise AssertionError(f"summary: {st}")
    inj = peer.injected
    if inj["points"] != 4 or inj["duplicate"] != 8 or inj["nan"] != 8 or inj["wrong_system"] != 8:
        raise AssertionError(f"injected: {inj}")
    if bad < 3 * 4:
        raise AssertionError(f"the client saw only {bad} bad-data chunks")
    last = seen["ODOMETRY"][-1]
    _close((last.x, last.y, last.z), enu_to_ned((1.0, 2.0, 3.0)), 1e-5, "hover through the link")
    # Both formats agree within HIL_STATE_QUATERNION's integer precision.
    h = seen["HIL_STATE_QUATERNION"][-1]
    _close(ned_from_geodetic(h.lat, h.lon, h.alt), (last.x, last.y, last.z), 0.006, "HIL_STATE_QUATERNION position")
    _close(h.attitude_quaternion, last.q, 1e-6, "attitude in both messages")
    if st["heartbeats_sent"] != 1:
        raise AssertionError(f"heartbeats in 0.5 s of plant time: {st['heartbeats_sent']}")


def test_gcs_listen():
    """tests/gcs_listen.py receives what a stack would send to UDP 14550 (here an ephemeral port)."""
    import csv
    import io

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import gcs_listen

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    port = rx.getsockname()[1]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [mavlink2.MAVLink_heartbeat_message(2, 8, 0, 0, 4, 3)]
    for i in range(5):
        msgs.append(mavlink2.MAVLink_local_position_ned_message(50 * i, 1.5 * i, -2.0, -3.25, 0.5, 0.0, -0.125))
        msgs.append(mavlink2.MAVLink_attitude_quaternion_message(50 * i, 1.0, 0.0, 0.0, 0.0, 0, 0, 0, [0, 0, 0, 0]))
        msgs.append(mavlink2.MAVLink_position_target_local_ned_message(50 * i, 1, 0, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    for m in msgs:
        tx.sendto(m.pack(mav), ("127.0.0.1", port))
        mav.seq = (mav.seq + 1) % 256
    tx.sendto(b"\xfd\x05garbage", ("127.0.0.1", port))
    buf = io.StringIO()
    summary = gcs_listen.listen(rx, 2.0, len(msgs), csv.writer(buf))
    rx.close()
    tx.close()
    rows = list(csv.reader(io.StringIO(buf.getvalue())))
    if summary["heartbeats"] != 1 or summary["position_targets"] != 5 or summary["rows"] != 10 or len(rows) != 10:
        raise AssertionError(f"gcs summary {summary}, {len(rows)} rows")
    lp = [r for r in rows if r[0] == "LOCAL_POSITION_NED"]
    if [float(x) for x in lp[2][4:10]] != [3.0, -2.0, -3.25, 0.5, 0.0, -0.125] or lp[2][3] != "100":
        raise AssertionError(f"LOCAL_POSITION_NED row {lp[2]}")


class _Two:
    """Two messages packed back to back (for the wrong-time test)."""

    def __init__(self, a, b):
        self.a, self.b = a, b

    def pack(self, mav):
        x = self.a.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return x + self.b.pack(mav)


def test_protocol_rate_mode_and_stop():
    sc = _scenario(duration=2.0, mode="rate", position=(0.0, 0.0, 5.0))
    args = _args(scenario=sc, state="odometry", stop_answering_at=0.25)
    port, th, box = _serve_in_thread(args)
    times = []

    def answer(m):
        return mavlink2.MAVLink_set_attitude_target_message(m.time_usec // 1000, 1, COMPONENT_ID, 128, [1, 0, 0, 0], 0, 0, 0, 0.5)

    _client_loop(port, answer, lambda m: times.append(m.time_usec), read_timeout=0.5)
    th.join(15)
    if "error" in box:
        raise box["error"]
    st = box["peer"].summary()
    if times[-1] != 249000 or len(times) != 250:
        raise AssertionError(f"stop answering at 0.25 s: last state {times[-1]}, {len(times)} states")
    if "stopped answering" not in st["ended"] or st["steps"] != 250:
        raise AssertionError(f"summary: {st}")


def test_protocol_realtime():
    sc = _scenario(duration=0.3)
    args = _args(scenario=sc, clock="realtime", state="odometry")
    port, th, box = _serve_in_thread(args)
    times = []
    hover = [0.5] * 4 + [0.0] * 12
    t0 = time.monotonic()
    _client_loop(port, lambda m: mavlink2.MAVLink_hil_actuator_controls_message(m.time_usec, hover, 0, 0), lambda m: times.append(m.time_usec))
    wall = time.monotonic() - t0
    th.join(10)
    if "error" in box:
        raise box["error"]
    if len(times) != 301 or not (0.29 < wall < 3.0):
        raise AssertionError(f"realtime: {len(times)} states in {wall:.3f} s")


def test_speed():
    md = Quad(_scenario(rotors={"arm_length": 0.25, "yaw_moment_per_force": 0.016, "force_min": 0.0, "force_max": 6.0, "time_constant": 0.02}))
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        md.step(("torque", [0.3, 0.3, 0.3, 0.3]))
    return (time.perf_counter() - t0) / n * 1e6


def self_test():
    tests = [
        test_hover,
        test_free_fall,
        test_yaw_torque_closed_form,
        test_torque_free_conservation,
        test_rate_mode_and_disturbances,
        test_tilted_thrust_and_rotor_layout,
        test_x_layouts_hexacopter_and_px4_commands,
        test_world_torque_changes_world_momentum,
        test_frames,
        test_protocol_lockstep_with_faults,
        test_protocol_rate_mode_and_stop,
        test_protocol_realtime,
        test_gcs_listen,
    ]
    failed = 0
    for t in tests:
        t0 = time.perf_counter()
        try:
            t()
            print(f"mavsim self-test: {t.__name__} ok ({time.perf_counter() - t0:.2f} s)", flush=True)
        except Exception as e:
            failed += 1
            print(f"mavsim self-test: {t.__name__} FAILED: {type(e).__name__}: {e}", flush=True)
    us = test_speed()
    print(f"mavsim self-test: model step (RK4, rotors with lag) {us:.1f} us", flush=True)
    print(f"mavsim self-test: {len(tests) - failed}/{len(tests)} passed", flush=True)
    return 1 if failed else 0


# ----------------------------------------------------------------------------------------------


class OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        sys.stderr.write(f"mavsim: error: {message} (see --help)\n")
        sys.exit(2)


def main(argv=None):
    ap = OneLineParser(description="MAVLink simulator peer for the igc bridge (see the module docstring)")
    ap.add_argument("--scenario", help="scenario TOML file")
    ap.add_argument("--port", type=int, default=4560)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    ap.add_argument("--state", choices=["odometry", "hil_state_quaternion", "both"], default="both")
    ap.add_argument("--stop-answering-at", type=float, metavar="T_SECONDS")
    ap.add_argument("--inject-faults", action="store_true")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random garbage")
    ap.add_argument("--duration", type=float, metavar="S", help="plant seconds (default: the scenario's)")
    ap.add_argument("--system-id", type=int, default=1)
    ap.add_argument("--accept-timeout", type=float, default=60.0, metavar="S")
    ap.add_argument("--nominal-force-max", type=float, help="ideal actuator: N per unit command (default m g / 2)")
    ap.add_argument("--nominal-arm-length", type=float, default=1.0, help="ideal actuator: l, m")
    ap.add_argument("--nominal-yaw-moment", type=float, default=1.0, help="ideal actuator: k, m")
    ap.add_argument(
        "--lag-model", choices=["exact", "held"], default="exact",
        help="motor lag: exact inside the step (default) or the stack's end-of-step force held over the step",
    )  # fmt: skip
    ap.add_argument("--truth", metavar="FILE", help="write the model's ENU position (x,y,z,t) to FILE")
    ap.add_argument("--truth-every", type=int, default=10, metavar="N", help="every N states (default 10)")
    ap.add_argument(
        "--px4-sim",
        action="store_true",
        help="as PX4's stock simulators: stamps from the epoch, no state until asked twice with "
        "MAV_CMD_SET_MESSAGE_INTERVAL, SYSTEM_TIME and HIL_SENSOR with every state (lockstep)",
    )
    ap.add_argument(
        "--alt-as-ned-z-mm",
        action="store_true",
        help="as jMAVSim: HIL_STATE_QUATERNION.alt is the NED z in mm (the ground reads 488 m "
        "below home), not the altitude above sea level",
    )
    ap.add_argument("--self-test", action="store_true", help="test the model and protocol, no bridge")
    args = ap.parse_args(argv)
    if args.self_test:
        return self_test()
    if not args.scenario:
        ap.error("--scenario is required")
    if not (0 <= args.port <= 65535):
        ap.error(f"--port must be 0..65535, got {args.port}")
    if not (1 <= args.system_id <= 255):
        ap.error(f"--system-id must be 1..255, got {args.system_id}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        ap.error(f"--duration must be a non-negative number, got {args.duration}")
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        peer = run(args)
    except ScenarioError as e:
        sys.stderr.write(f"mavsim: error: {e}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("mavsim: error: interrupted\n")
        return 130
    except Terminated:
        sys.stderr.write("mavsim: error: terminated by SIGTERM before a bridge connected\n")
        return 143
    except Exception as e:  # one line, not a traceback
        sys.stderr.write(f"mavsim: error: {type(e).__name__}: {e}\n")
        return 1
    if peer.terminated:
        return 143
    if peer.diverged:
        sys.stderr.write(f"mavsim: error: {peer.ended}\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
