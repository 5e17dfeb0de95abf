"""A scenario flown from Python gives igc sim's log.csv bit for bit; the flight's time beside
igc sim's (printed, not asserted)."""

import csv
import json
import subprocess
import time

import numpy as np
import pytest

import igc
from conftest import PY_SCENARIOS, SCENARIOS


def read_log(path):
    """log.csv's columns as float64 arrays. Python's float() is correctly rounded and the writer
    prints shortest round-trip text, so this gives back the bits the writer had."""
    with open(path, newline="") as f:
        rows = csv.reader(f)
        header = next(rows)
        values = [[float(x) for x in row] for row in rows]
    return header, np.array(values, dtype=np.float64).T


def same_bits(a, b):
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


# Torque mode, no rotors; quad X with rotor columns and `sat`; rate mode with obstacles and
# faults-free param script; the Hummingbird scenario of the RotorPy example.
CASES = [
    SCENARIOS / "paper-simulink.toml",
    SCENARIOS / "paper-simulink-quad-x.toml",
    SCENARIOS / "paper-obstacles.toml",
    SCENARIOS / "paper-simulink-retuned.toml",
    PY_SCENARIOS / "rotorpy-hummingbird.toml",
]


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_flight_equals_igc_sim_log_bit_for_bit(path, igc_bin, tmp_path):
    started = time.perf_counter()
    run = subprocess.run(
        [igc_bin, "sim", str(path), "--out", str(tmp_path), "--no-plots", "--quiet"],
        capture_output=True, text=True, timeout=600,
    )
    sim_process_s = time.perf_counter() - started
    assert run.returncode == 0, run.stderr
    sim_wall_s = json.loads(run.stdout)["wall_time_s"]
    header, columns = read_log(tmp_path / "log.csv")

    sc = igc.Scenario(path)
    started = time.perf_counter()
    flight = igc.fly(sc)
    py_s = time.perf_counter() - started

    assert flight.columns == header
    assert len(flight) == columns.shape[1]
    for k, name in enumerate(header):
        assert same_bits(flight[name], columns[k]), f"{path.name}: column {name} differs"
    for name in igc.LOG_INTEGER_COLUMNS:
        if name in flight:
            assert flight[name].dtype == np.uint8
    print(
        f"\n{path.stem}: igc sim {sim_wall_s:.3f} s flight ({sim_process_s:.3f} s process), "
        f"igc.fly {flight.wall_s:.3f} s flight ({py_s:.3f} s with the arrays): "
        f"{100 * (py_s / sim_wall_s - 1):+.1f} % against igc sim's flight"
    )


def test_duration_and_pandas():
    sc = igc.Scenario(SCENARIOS / "paper-simulink.toml")
    flight = igc.fly(sc, duration=2.0)
    # The last logged row at or before 2 s (a row every rates.log_every steps).
    assert 1.9 < flight["t"][-1] <= 2.0
    pd = pytest.importorskip("pandas")
    df = flight.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == flight.columns
    assert np.array_equal(df["dist"].to_numpy(), flight["dist"])


def test_with_keys_changes_the_flight():
    sc = igc.Scenario(SCENARIOS / "paper-simulink.toml")
    heavier = sc.with_keys({"vehicle.mass": 0.9, "initial.position": [10, 0, 0]})
    assert heavier.mass == 0.9 and sc.mass == 0.7
    assert igc.Scenario.from_str(heavier.to_toml()).mass == 0.9
    a, b = igc.fly(sc, 1.0), igc.fly(heavier, 1.0)
    assert a["px"][0] == 20.0 and b["px"][0] == 10.0
    # An integer where the file has a float is the float; a new table is made on the way.
    assert sc.with_key("gains.k_p", 1).to_toml().count("k_p = 1.0") == 1
