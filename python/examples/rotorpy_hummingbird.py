"""RotorPy's Hummingbird flies the paper's curve with the paper's guidance and controller
(igc), RotorPy's rigid body and motors doing the flying. Prints max |D| over the last 10 s
and writes a figure of the path and |D|.

    python python/examples/rotorpy_hummingbird.py [--aero] [--wind W] [--duration S] [--out FIG.png]

--aero switches RotorPy's drag on (off by default: the tracking figure is quoted without it);
--wind W blows a constant W m/s along x (RotorPy's ConstantWind).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCENARIO = os.path.join(HERE, "..", "scenarios", "rotorpy-hummingbird.toml")


def fly(duration: float = None, aero: bool = False, wind: float = 0.0, scenario_path: str = SCENARIO):
    """Flies the Hummingbird in RotorPy; returns (RotorPy's result, the controller, scenario)."""
    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.wind.default_winds import ConstantWind, NoWind
    from rotorpy.world import World

    import igc
    from igc.rotorpy import IgcController

    scenario = igc.Scenario(scenario_path)
    duration = scenario.duration if duration is None else duration
    x0 = scenario.initial_state()
    initial = {
        "x": np.array(x0.p), "v": np.array(x0.v),
        "q": np.array([x0.q[1], x0.q[2], x0.q[3], x0.q[0]]),  # RotorPy: [x, y, z, w]
        "w": np.zeros(3), "wind": np.zeros(3),
        "rotor_speeds": np.full(4, np.sqrt(scenario.mass * scenario.g / 4 / quad_params["k_eta"])),
    }
    abstraction = "cmd_motor_speeds" if scenario.control_mode == "torque" else "cmd_ctbr"
    vehicle = Multirotor(quad_params, initial_state=initial, control_abstraction=abstraction, aero=aero)
    controller = IgcController(scenario, quad_params)
    env = Environment(
        vehicle=vehicle,
        controller=controller,
        trajectory=controller.trajectory(),
        wind_profile=ConstantWind(wind, 0, 0) if wind else NoWind(),
        # The curve spans about 20 m: RotorPy's default world is a 6 m box.
        world=World.empty((-40, 40, -40, 40, -40, 40)),
        sim_rate=scenario.plant_hz,
    )
    result = env.run(t_final=duration, use_mocap=False, terminate=False, plot=False, animate_bool=False, verbose=False)
    return result, controller, scenario


def last_max_dist(controller, window_s: float = 10.0) -> float:
    """max |D| (m) over the last ``window_s`` s of the flight."""
    h = controller.history
    t = h["t"]
    return float(np.max(h["dist"][t >= t[-1] - window_s]))


def figure(result, controller, path: str) -> str:
    """The path (y-z, where the curve's loop lies) and |D| against time, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = controller.history
    x = result["state"]["x"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(h["r_star"][:, 1], h["r_star"][:, 2], "k--", lw=1, label="closest curve point r*")
    ax1.plot(x[:, 1], x[:, 2], lw=1.2, label="RotorPy Hummingbird")
    ax1.set_xlabel("y, m")
    ax1.set_ylabel("z, m")
    ax1.set_aspect("equal")
    ax1.legend(loc="lower right", fontsize=8)
    ax2.semilogy(h["t"], np.maximum(h["dist"], 1e-9))
    ax2.set_xlabel("t, s")
    ax2.set_ylabel("|D|, m")
    ax2.grid(True, which="both", alpha=0.3)
    fig.suptitle("igc guidance and controller in RotorPy: the paper's curve")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aero", action="store_true", help="RotorPy's drag on")
    ap.add_argument("--wind", type=float, default=0.0, help="constant wind along x, m/s")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    ap.add_argument("--out", default="rotorpy-hummingbird.png", help="the figure's file")
    a = ap.parse_args()
    started = time.perf_counter()
    result, controller, scenario = fly(a.duration, a.aero, a.wind)
    wall = time.perf_counter() - started
    t = controller.history["t"]
    print(f"{scenario.path}: {t[-1]:.1f} s flown in RotorPy in {wall:.1f} s wall")
    print(f"max |D| over the last 10 s: {last_max_dist(controller):.3e} m")
    print(f"figure: {figure(result, controller, a.out)}")


if __name__ == "__main__":
    main()
