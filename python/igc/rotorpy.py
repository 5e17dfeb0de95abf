"""The paper's guidance and controller inside RotorPy (https://github.com/spencerfolk/rotorpy,
3.0.0): :class:`IgcController` has RotorPy's controller interface, so RotorPy's own
``Environment`` flies it with RotorPy's rigid body, motors, aerodynamics and wind.

- Torque mode (``control.mode = "torque"``): the inner loop's torque and the outer loop's
  thrust are mixed to rotor forces through the scenario's rotor geometry (PX4's desaturation
  at the rotors' limits) and sent as motor speeds, ``sqrt(f / k_eta)``: use RotorPy's
  ``control_abstraction="cmd_motor_speeds"``.
- Rate mode (``control.mode = "rate"``, the paper's rate-mode experiment): collective thrust
  and body rates, ``control_abstraction="cmd_ctbr"`` (RotorPy's own rate loop, gain ``k_w``
  of its quad_params, tracks the rates).

RotorPy's quaternions are ``[x, y, z, w]`` and its angular velocity is body-frame; both are
converted here. Every ``update`` runs the inner loop; guidance and the outer loop run at the
scenario's outer rate, as in the process set. Run RotorPy at the scenario's ``plant_hz``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from . import Scenario, State

__all__ = ["IgcController", "CurveTrajectory", "motor_speeds"]


def motor_speeds(rotor_forces: np.ndarray, k_eta: float) -> np.ndarray:
    """Motor speeds (rad/s) that make ``rotor_forces`` (N) with thrust coefficient ``k_eta``
    (N/(rad/s)^2): ``sqrt(f / k_eta)``, a negative force asking for zero."""
    return np.sqrt(np.maximum(np.asarray(rotor_forces, dtype=float), 0.0) / k_eta)


class IgcController:
    """RotorPy's controller interface (``update(t, state, flat_output)``) over the scenario's
    guidance, outer and inner loop.

    ``scenario``: an :class:`igc.Scenario` whose ``[vehicle]`` is RotorPy's vehicle (e.g.
    ``python/scenarios/rotorpy-hummingbird.toml`` for the Hummingbird). ``quad_params``:
    RotorPy's parameters of the same vehicle (``k_eta`` converts forces to motor speeds).
    ``flat_output`` is ignored: the vector field is the reference. After a flight,
    ``history`` holds each update's ``t``, ``dist`` (``|D|``, m), ``r_star`` (m), ``mode``
    and ``sat`` as numpy arrays.
    """

    def __init__(self, scenario: Scenario, quad_params: Mapping[str, Any]):
        self.scenario = scenario
        self.mode: str = scenario.control_mode
        if self.mode == "torque" and scenario.rotor_count is None:
            raise ValueError(
                f"{scenario.path}: torque mode in RotorPy needs [vehicle.rotors] (the rotor "
                "geometry that mixes the torque to motor speeds)"
            )
        self.k_eta: float = float(quad_params["k_eta"])
        self._controller = scenario.controller()
        self._history: Dict[str, List[Any]] = {
            "t": [], "dist": [], "r_star": [], "mode": [], "sat": []
        }
        self._r_star = np.array(scenario.initial_state().p)

    def update(self, t: float, state: Mapping[str, np.ndarray], flat_output: Any) -> Dict[str, Any]:
        """One control step at RotorPy's ``state`` (``x``, ``v``, ``q`` as ``[x, y, z, w]``,
        ``w`` body rates): RotorPy's command dictionary."""
        qx, qy, qz, qw = state["q"]
        s = State.from_body_rates(
            float(t), list(state["x"]), list(state["v"]), [qw, qx, qy, qz], list(state["w"])
        )
        out = self._controller.update(s)
        h = self._history
        h["t"].append(float(t))
        h["dist"].append(out["dist"])
        h["r_star"].append(out["r_star"])
        h["mode"].append(out["mode"])
        h["sat"].append(out["sat"])
        self._r_star = out["r_star"]
        thrust = out["thrust"]
        if self.mode == "torque":
            forces = out["rotor_forces"]
            return {
                "cmd_motor_speeds": motor_speeds(forces, self.k_eta),
                "cmd_motor_thrusts": np.asarray(forces),
                "cmd_thrust": thrust,
                "cmd_moment": out["torque_body"],
                "cmd_q": np.array([qx, qy, qz, qw]),
                "cmd_w": np.zeros(3),
                "cmd_v": np.zeros(3),
            }
        return {
            "cmd_thrust": thrust,
            "cmd_w": out["omega_body"],
            "cmd_moment": np.zeros(3),
            "cmd_q": np.array([qx, qy, qz, qw]),
            "cmd_v": np.zeros(3),
        }

    @property
    def history(self) -> Dict[str, np.ndarray]:
        """Each update's ``t`` (s), ``dist`` (m), ``r_star`` (N, 3) m, ``mode`` and ``sat``."""
        return {k: np.asarray(v) for k, v in self._history.items()}

    def trajectory(self) -> "CurveTrajectory":
        """A RotorPy trajectory (``update(t)`` -> flat outputs) at the closest curve point of
        the last update: what RotorPy's plots draw as the reference."""
        return CurveTrajectory(self)


class CurveTrajectory:
    """RotorPy's trajectory interface for the vector field's reference: the closest curve
    point ``r*`` of the controller's last update as ``x``, no derivatives, yaw 0. The field
    has no time-parameterised reference; this is for RotorPy's plots and exit checks."""

    def __init__(self, controller: IgcController):
        self._controller = controller

    def update(self, t: float) -> Dict[str, Any]:
        """RotorPy's flat outputs at ``t``."""
        z = np.zeros(3)
        return {
            "x": np.array(self._controller._r_star, dtype=float),
            "x_dot": z, "x_ddot": z, "x_dddot": z, "x_ddddot": z,
            "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0,
        }
