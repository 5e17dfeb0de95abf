"""The paper's vector-field guidance and backstepping controller (igc-core) from Python.

Load and check a scenario (:class:`Scenario`; errors raise :class:`ScenarioError` with the
file, line and key), change its keys (:meth:`Scenario.with_keys`), fly it in-process
(:func:`fly`: every ``log.csv`` column as a numpy array, :meth:`Flight.to_pandas`), evaluate
the field, the closest curve point and the obstacles at arrays of points
(:meth:`Scenario.field`, :meth:`Scenario.closest`, :meth:`Scenario.obstacles`), step the laws
by hand (:class:`Guidance`, :class:`OuterLoop`, :class:`InnerLoop`, :class:`Controller`), run
an ``igc sweep`` file (:func:`sweep`), and fly the controller inside RotorPy (:mod:`igc.rotorpy`).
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
    sweep_table,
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
    "sweep",
    "SweepTable",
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


class SweepTable:
    """A sweep's table: ``flights.csv``'s columns (``table["max_dist_10_20"]``,
    ``table.columns``), one entry per flight. Columns whose every cell is a number (or empty,
    read as NaN) are float64 arrays; the others (``success``, ``error``) arrays of str.
    ``table.cells`` keeps the CSV text of every cell."""

    def __init__(self, header: List[str], rows: List[List[str]]):
        self.columns: List[str] = list(header)
        self.cells: List[List[str]] = rows
        self._arrays: Dict[str, np.ndarray] = {}
        for k, name in enumerate(header):
            texts = [row[k] for row in rows]
            try:
                values = np.array([float(x) if x != "" else np.nan for x in texts])
            except ValueError:
                values = np.array(texts, dtype=str)
            self._arrays[name] = values

    def __getitem__(self, column: str) -> np.ndarray:
        """The column ``column`` (a ``flights.csv`` header name)."""
        try:
            return self._arrays[column]
        except KeyError:
            raise KeyError(
                f"no column {column!r}; the table has {', '.join(self.columns)}"
            ) from None

    def __len__(self) -> int:
        """Number of flights."""
        return len(self.cells)

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as e:
            raise ImportError("SweepTable.to_pandas needs pandas: pip install pandas") from e
        return pd.DataFrame({c: self._arrays[c] for c in self.columns})

    def __repr__(self) -> str:
        return f"SweepTable({len(self)} flights, {len(self.columns)} columns)"


def sweep(path: Union[str, "os.PathLike[str]"], threads: Optional[int] = None) -> SweepTable:
    """Flies every flight of the ``igc sweep`` file at ``path`` in-process on ``threads``
    threads (default: one per core; the GIL released) and returns its table: the rows
    ``igc sweep`` writes to ``flights.csv``, without its files and figures. A sweep file that
    breaks a rule raises ValueError naming the file, line and key."""
    header, rows = sweep_table(os.fspath(path), threads)
    return SweepTable(header, rows)
