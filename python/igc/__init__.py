"""The paper's vector-field guidance and backstepping controller (igc-core) from Python.

Load and check a scenario (:class:`Scenario`; errors raise :class:`ScenarioError` with the
file, line and key), change its keys (:meth:`Scenario.with_keys`), fly it in-process
(:func:`fly`: every ``log.csv`` column as a numpy array, :meth:`Flight.to_pandas`), evaluate
the field, the closest curve point and the obstacles at arrays of points
(:meth:`Scenario.field`, :meth:`Scenario.closest`, :meth:`Scenario.obstacles`), step the laws
by hand (:class:`Guidance`, :class:`OuterLoop`, :class:`InnerLoop`, :class:`Controller`), and
fly the controller inside RotorPy (:mod:`igc.rotorpy`).
"""

from __future__ import annotations

from typing import Dict, Iterator, List, Optional, Union
import os

import numpy as np

from ._igc import (
    LOG_INTEGER_COLUMNS,
    Controller,
    FieldSample,
    FlightDiverged,
    Guidance,
    InnerLoop,
    OuterLoop,
    Scenario,
    ScenarioError,
    Setpoint,
    State,
)

__all__ = [
    "Controller",
    "FieldSample",
    "Flight",
    "FlightDiverged",
    "Guidance",
    "InnerLoop",
    "LOG_INTEGER_COLUMNS",
    "OuterLoop",
    "Scenario",
    "ScenarioError",
    "Setpoint",
    "State",
    "fly",
    "load",
]


def load(path: Union[str, "os.PathLike[str]"]) -> Scenario:
    """Reads and checks the scenario file at ``path`` (raises :class:`ScenarioError`)."""
    return Scenario(path)


class Flight:
    """A flight's log: every ``log.csv`` column (``flight["px"]``, ``flight.columns``) as a
    numpy array, one entry per logged row, and the flight's wall time ``wall_s`` (s)."""

    def __init__(self, columns: List[str], arrays: List[np.ndarray], wall_s: float):
        self.columns: List[str] = list(columns)
        self._arrays: Dict[str, np.ndarray] = dict(zip(columns, arrays))
        self.wall_s: float = wall_s

    def __getitem__(self, column: str) -> np.ndarray:
        """The column ``column`` (a ``log.csv`` header name)."""
        try:
            return self._arrays[column]
        except KeyError:
            raise KeyError(
                f"no column {column!r}; the log has {', '.join(self.columns)}"
            ) from None

    def __contains__(self, column: object) -> bool:
        return column in self._arrays

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        """Number of logged rows."""
        return len(self._arrays["t"])

    def as_dict(self) -> Dict[str, np.ndarray]:
        """The columns as a dict of arrays (the arrays themselves, not copies)."""
        return dict(self._arrays)

    def to_pandas(self):
        """The log as a pandas DataFrame, columns in ``log.csv`` order (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as e:
            raise ImportError("Flight.to_pandas needs pandas: pip install pandas") from e
        return pd.DataFrame({c: self._arrays[c] for c in self.columns})

    def __repr__(self) -> str:
        return f"Flight({len(self)} rows, {len(self.columns)} columns, {self.wall_s:.3f} s wall)"


def fly(scenario: Scenario, duration: Optional[float] = None) -> Flight:
    """Flies ``scenario`` in-process (``igc sim``'s closed loop, the GIL released) for its
    ``duration`` or ``duration`` s: the same numbers ``igc sim`` writes to ``log.csv``.
    Raises :class:`FlightDiverged` when the state stops being finite."""
    columns, arrays, wall_s = scenario.fly_columns(duration)
    return Flight(columns, arrays, wall_s)
