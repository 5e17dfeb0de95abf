"""The laws stepped by hand from numpy state."""

import numpy as np

import igc
from conftest import SCENARIOS


def test_guidance_outer_inner_by_hand():
    sc = igc.Scenario(SCENARIOS / "paper-simulink.toml")
    x = sc.initial_state()
    sample = sc.guidance().step(x)
    # The guidance's first step searches globally, as the stateless field does.
    assert np.array_equal(sample.F, sc.field_at(x.p, x.t)["F"])
    assert sample.df_dp.shape == (3, 3)
    outer = sc.outer_loop()
    sp = outer.step(x, sample, 1.0 / sc.outer_hz)
    assert sp.thrust > 0 and np.isfinite(sp.q_d).all() and np.isfinite(sp.a).all()
    assert np.array_equal(sp.z_p, sample.d)
    out = sc.inner_loop().step(x, sp, 1.0 / sc.plant_hz)
    assert out["omega_body"] is None and np.isfinite(out["torque_world"]).all()
    assert out["thrust"] == sp.thrust


def test_state_from_body_rates():
    q = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])  # 0.5 rad about z
    s = igc.State.from_body_rates(0.0, [0, 0, 0], [0, 0, 0], q, [1.0, 0.0, 0.0])
    assert np.allclose(s.omega_world, [np.cos(0.5), np.sin(0.5), 0.0])


def test_controller_mixes_rotor_forces():
    sc = igc.Scenario(SCENARIOS / "paper-simulink-quad-x.toml")
    c = sc.controller()
    out = c.update(sc.initial_state())
    assert out["rotor_forces"].shape == (4,)
    assert np.all(out["rotor_forces"] >= 0.2 - 1e-12) and np.all(out["rotor_forces"] <= 5.0 + 1e-12)
    rate = igc.Scenario(SCENARIOS / "paper-obstacles.toml").controller()
    x = igc.Scenario(SCENARIOS / "paper-obstacles.toml").initial_state()
    out = rate.update(x)
    assert out["omega_body"].shape == (3,) and out["rotor_forces"] is None
