"""Type stubs of igc._igc, the Rust extension (igc-core through pyo3)."""

from os import PathLike
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Vec3 = Union[Sequence[float], npt.NDArray[np.float64]]
_Quat = Union[Sequence[float], npt.NDArray[np.float64]]
_Times = Union[float, npt.NDArray[np.float64]]

LOG_INTEGER_COLUMNS: List[str]
"""The log columns that hold integers (uint8 arrays): mode, failsafe, sat."""

def sweep_table(
    path: Union[str, "PathLike[str]"], threads: Optional[int] = None
) -> Tuple[List[str], List[List[str]]]:
    """Flies an ``igc sweep`` file's flights (the GIL released): flights.csv's header and each
    flight's cells as text, in flight order. See igc.sweep."""

class ScenarioError(ValueError):
    """A scenario that cannot be read or breaks a rule."""

    file: str
    """The scenario file (``<string>`` for text)."""
    line: Optional[int]
    """1-based line, when known (None for keys set from Python)."""
    key: Optional[str]
    """The dotted key, e.g. ``vehicle.mass`` or ``obstacle[2].radius``."""
    message: str
    """What is wrong."""

class FlightDiverged(RuntimeError):
    """A flight whose state stopped being finite."""

    t: float
    """Time of the last finite state, s."""
    p: List[float]
    """Its position, m."""
    v: List[float]
    """Its velocity, m/s."""

class Scenario:
    """A checked scenario file: the curve, obstacles and vehicle built, every rule checked."""

    def __init__(self, path: Union[str, "PathLike[str]"]) -> None:
        """Reads and checks the scenario file at ``path`` (raises ScenarioError)."""
    @staticmethod
    def from_str(text: str, path: Union[str, "PathLike[str]"] = "<string>") -> "Scenario":
        """Checks scenario text; ``path`` names it in errors."""
    def with_keys(self, changes: Mapping[str, Any]) -> "Scenario":
        """A copy with the keys of ``changes`` set (``{"vehicle.mass": 0.8}``), checked again."""
    def with_key(self, key: str, value: Any) -> "Scenario":
        """A copy with one key set (``"obstacle[0].radius"``, ``"gains.k_p"``), checked again."""
    def to_toml(self) -> str:
        """The scenario as TOML text, with every change made since it was read."""
    @property
    def path(self) -> str:
        """The file the scenario came from."""
    @property
    def description(self) -> str:
        """The file's ``description``."""
    @property
    def duration(self) -> float:
        """Simulated time of a flight, s."""
    @property
    def plant_hz(self) -> float:
        """Plant and inner loop rate, Hz."""
    @property
    def outer_hz(self) -> float:
        """Guidance and outer loop rate, Hz."""
    @property
    def mass(self) -> float:
        """The controller's vehicle mass, kg."""
    @property
    def g(self) -> float:
        """Gravity, m/s^2."""
    @property
    def control_mode(self) -> str:
        """``"torque"`` or ``"rate"``."""
    @property
    def rotor_count(self) -> Optional[int]:
        """Rotors of the controller's vehicle (None without a rotor model)."""
    @property
    def log_columns(self) -> List[str]:
        """The columns of this scenario's ``log.csv``, in order."""
    def initial_state(self) -> "State":
        """The ``[initial]`` state at t = 0."""
    def fly_columns(
        self, duration: Optional[float] = None
    ) -> Tuple[List[str], List[npt.NDArray[Any]], float]:
        """Flies in-process (the GIL released): column names, arrays, wall time (s). See igc.fly."""
    def field(self, points: npt.NDArray[np.float64], t: _Times) -> Dict[str, npt.NDArray[Any]]:
        """The field at ``points`` (N, 3) m and times ``t`` (s; a number or (N,)): ``F`` (N, 3),
        ``dist`` (N,), ``r_star`` (N, 3), ``s_star`` (N,), ``mode`` (N,) uint8, ``obs_dist`` (N,)."""
    def field_at(self, p: _Vec3, t: float) -> Dict[str, Any]:
        """The field at one point: the keys of ``field``, as floats and lists."""
    def closest(self, points: npt.NDArray[np.float64], t: _Times) -> Dict[str, npt.NDArray[np.float64]]:
        """The global closest curve point: ``s`` (N,), ``r`` (N, 3) m, ``dist`` (N,) m."""
    def obstacles(self, points: npt.NDArray[np.float64], t: _Times) -> Dict[str, npt.NDArray[Any]]:
        """The nearest obstacle: ``distance`` (N,) m, ``index`` (N,) int64 (-1: none),
        ``point`` (N, 3) m, ``inside`` (N,) bool."""
    def guidance(self) -> "Guidance":
        """The guidance law, to step by hand."""
    def outer_loop(self) -> "OuterLoop":
        """The outer loop (steps 1-2), to step by hand."""
    def inner_loop(self) -> "InnerLoop":
        """The inner loop (steps 3-4), to step by hand."""
    def controller(self) -> "Controller":
        """Guidance, outer and inner loop chained at the scenario's rates."""

class State:
    """Vehicle state: ``t`` s, ``p`` m, ``v`` m/s, ``q`` [w, x, y, z] body to world (FLU, z up),
    ``omega_world`` rad/s (world frame)."""

    def __init__(self, t: float, p: _Vec3, v: _Vec3, q: _Quat, omega_world: _Vec3) -> None:
        """A state from world-frame angular velocity."""
    @staticmethod
    def from_body_rates(t: float, p: _Vec3, v: _Vec3, q: _Quat, omega_body: _Vec3) -> "State":
        """A state from body-frame angular velocity (gyros, RotorPy)."""
    @property
    def t(self) -> float:
        """s"""
    @property
    def p(self) -> npt.NDArray[np.float64]:
        """Position, m (3,)."""
    @property
    def v(self) -> npt.NDArray[np.float64]:
        """Velocity, m/s (3,)."""
    @property
    def q(self) -> npt.NDArray[np.float64]:
        """Orientation [w, x, y, z] (4,)."""
    @property
    def omega_world(self) -> npt.NDArray[np.float64]:
        """Angular velocity, world frame, rad/s (3,)."""

class FieldSample:
    """One guidance step's output."""

    @property
    def t(self) -> float:
        """s"""
    @property
    def F(self) -> npt.NDArray[np.float64]:
        """The field, m/s (3,)."""
    @property
    def df_dp(self) -> npt.NDArray[np.float64]:
        """dF/dp, 1/s (3, 3)."""
    @property
    def df_dt(self) -> npt.NDArray[np.float64]:
        """dF/dt, m/s^2 (3,)."""
    @property
    def d(self) -> npt.NDArray[np.float64]:
        """D = p - r*, m (3,)."""
    @property
    def r_star(self) -> npt.NDArray[np.float64]:
        """The closest curve point, m (3,)."""
    @property
    def s_star(self) -> float:
        """Its curve parameter."""
    @property
    def mode(self) -> int:
        """0 follow, 1 blend, 2 avoid."""
    @property
    def obs_dist(self) -> float:
        """Distance to the nearest obstacle, m (inf without obstacles)."""

class Setpoint:
    """One outer step's output."""

    @property
    def t(self) -> float:
        """The state's time, s."""
    @property
    def thrust(self) -> float:
        """Collective thrust, N."""
    @property
    def q_d(self) -> npt.NDArray[np.float64]:
        """Desired orientation [w, x, y, z] (4,)."""
    @property
    def omega_d(self) -> npt.NDArray[np.float64]:
        """Desired angular velocity, world, rad/s (3,)."""
    @property
    def omega_d_dot(self) -> npt.NDArray[np.float64]:
        """Its derivative, rad/s^2 (3,)."""
    @property
    def a(self) -> npt.NDArray[np.float64]:
        """Acceleration asked for, m/s^2 (3,)."""
    @property
    def z_p(self) -> npt.NDArray[np.float64]:
        """z_p = D, m (3,)."""
    @property
    def z_v(self) -> npt.NDArray[np.float64]:
        """z_v = v - F, m/s (3,)."""
    @property
    def z_vi(self) -> npt.NDArray[np.float64]:
        """z_vI, m (3,)."""
    @property
    def v_pv(self) -> float:
        """V_{p,v}."""

class Guidance:
    """The guidance law: field, closest-point tracker, circulation, derivatives."""

    def step(self, state: State) -> FieldSample:
        """One guidance step at the state's position and time."""

class OuterLoop:
    """The outer loop (steps 1-2)."""

    def step(self, state: State, sample: FieldSample, dt: float) -> Setpoint:
        """One outer step; ``dt`` is the outer period, s."""
    @property
    def z_vi(self) -> npt.NDArray[np.float64]:
        """The velocity error's integral, m (3,)."""

class InnerLoop:
    """The inner loop (steps 3-4)."""

    def step(self, state: State, setpoint: Setpoint, dt: float) -> Dict[str, Any]:
        """One inner step: ``thrust``, ``torque_world``, ``omega_body`` (rate mode, else None),
        ``z_o``, ``z_w``, ``z_wi``, ``v_ow``."""

class Controller:
    """Guidance, outer and inner loop chained at the scenario's rates, with the rotor mix."""

    def update(self, state: State) -> Dict[str, Any]:
        """One control step: ``thrust``, ``torque_body``, ``torque_world``, ``omega_body``,
        ``rotor_forces``, ``sat``, ``dist``, ``mode``, ``F``, ``r_star``."""
