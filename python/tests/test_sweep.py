"""A sweep run from Python gives the rows igc sweep writes to flights.csv."""

import csv
import subprocess

import numpy as np
import pytest

import igc
from conftest import ROOT


def test_sweep_table_equals_igc_sweep_flights_csv(igc_bin, tmp_path):
    study = ROOT / "studies" / "example.toml"
    run = subprocess.run(
        [igc_bin, "sweep", str(study), "--out", str(tmp_path), "--no-plots", "--quiet", "--threads", "2"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stderr
    with open(tmp_path / "flights.csv", newline="") as f:
        rows = list(csv.reader(f))
    table = igc.sweep(study, threads=2)
    assert table.columns == rows[0]
    assert table.cells == rows[1:]
    assert len(table) == 12
    assert table["flight"].dtype == np.float64 and np.array_equal(table["flight"], np.arange(12))
    with pytest.raises(ValueError, match="example"):
        igc.sweep(ROOT / "studies" / "missing-example.toml")
