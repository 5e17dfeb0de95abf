"""The controller inside RotorPy: the Hummingbird scenario is RotorPy's Hummingbird, and
RotorPy's Environment flying igc's guidance and controller tracks the paper's curve."""

import os
import sys
import tomllib

import numpy as np
import pytest

from conftest import PY_SCENARIOS, ROOT

sys.path.insert(0, str(ROOT / "python" / "examples"))
rotorpy_params = pytest.importorskip("rotorpy.vehicles.hummingbird_params")


def test_scenario_is_rotorpys_hummingbird():
    qp = rotorpy_params.quad_params
    doc = tomllib.loads((PY_SCENARIOS / "rotorpy-hummingbird.toml").read_text())
    v = doc["vehicle"]
    assert v["mass"] == qp["mass"]
    assert v["inertia"] == [qp["Ixx"], qp["Iyy"], qp["Izz"]]
    r = v["rotors"]
    assert r["force_max"] == pytest.approx(qp["k_eta"] * qp["rotor_speed_max"] ** 2, rel=1e-15)
    assert r["force_min"] == qp["k_eta"] * qp["rotor_speed_min"] ** 2
    assert r["time_constant"] == qp["tau_m"]
    for k, rotor in enumerate(r["rotor"]):
        flu = qp["rotor_pos"][f"r{k + 1}"]
        frd = [flu[0], -flu[1], -flu[2]]
        assert np.allclose(rotor["position_frd"], frd, rtol=0, atol=1e-15)
        km = -qp["rotor_directions"][k] * qp["k_m"] / qp["k_eta"]
        assert rotor["km"] == pytest.approx(km, rel=1e-15)


def test_rotorpy_flies_the_curve_within_a_centimetre(tmp_path):
    import rotorpy_hummingbird as example

    result, controller, scenario = example.fly(duration=20.0, aero=False)
    worst = example.last_max_dist(controller, 10.0)
    fig = example.figure(result, controller, str(tmp_path / "rotorpy-hummingbird.png"))
    print(f"\nRotorPy Hummingbird, no drag: max |D| over the last 10 s of 20 s = {worst:.3e} m; figure {fig}")
    assert os.path.getsize(fig) > 10_000
    assert worst <= 0.01


def test_rate_mode_command():
    import igc
    from igc.rotorpy import IgcController

    sc = igc.Scenario(PY_SCENARIOS / "rotorpy-hummingbird.toml").with_key("control.mode", "rate")
    c = IgcController(sc, rotorpy_params.quad_params)
    x = sc.initial_state()
    state = {"x": x.p, "v": x.v, "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3)}
    cmd = c.update(0.0, state, None)
    assert set(cmd) >= {"cmd_thrust", "cmd_w"} and cmd["cmd_w"].shape == (3,)
    assert cmd["cmd_thrust"] > 0
