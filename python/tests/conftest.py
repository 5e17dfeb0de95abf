"""Shared paths for the package's tests: the checkout's scenarios and the `igc` binary
(`IGC_BIN`, else the checkout's target/release/igc, which tools/test builds first)."""

import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
PY_SCENARIOS = ROOT / "python" / "scenarios"


@pytest.fixture(scope="session")
def igc_bin() -> str:
    path = os.environ.get("IGC_BIN") or str(ROOT / "target" / "release" / "igc")
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        found = shutil.which("igc")
        if found is None:
            pytest.fail(f"no igc binary at {path} (cargo build --release --bin igc, or set IGC_BIN)")
        path = found
    return path
