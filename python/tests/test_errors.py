"""A bad scenario raises ScenarioError with the file, line and key (the core's structured
error, not its message parsed)."""

import pytest

import igc
from conftest import SCENARIOS


def write_broken(tmp_path, old, new):
    text = (SCENARIOS / "paper-simulink.toml").read_text()
    assert old in text
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new, 1))
    line = text[: text.index(old)].count("\n") + 1
    return path, line


def test_rule_broken_names_file_line_and_key(tmp_path):
    path, line = write_broken(tmp_path, "mass = 0.7", "mass = -0.7")
    with pytest.raises(igc.ScenarioError) as e:
        igc.Scenario(path)
    assert e.value.file == str(path)
    assert e.value.line == line
    assert e.value.key == "vehicle.mass"
    assert "vehicle.mass" in str(e.value) and f":{line}:" in str(e.value)
    assert isinstance(e.value, ValueError)


def test_unknown_key_names_file_line_and_key(tmp_path):
    path, line = write_broken(tmp_path, "k_p = 0.1", "k_pp = 0.1")
    with pytest.raises(igc.ScenarioError) as e:
        igc.Scenario(path)
    assert (e.value.file, e.value.line) == (str(path), line)
    assert e.value.key == "gains.k_pp"
    assert "k_pp" in e.value.message


def test_bad_curve_expression_names_its_key(tmp_path):
    path, line = write_broken(tmp_path, 'y = "10*cos(s)"', 'y = "10*cos(s"')
    with pytest.raises(igc.ScenarioError) as e:
        igc.Scenario(path)
    assert (e.value.line, e.value.key) == (line, "curve.y")


def test_missing_file():
    with pytest.raises(igc.ScenarioError) as e:
        igc.Scenario("/nonexistent/scenario.toml")
    assert e.value.file == "/nonexistent/scenario.toml" and e.value.line is None
    assert "cannot read" in e.value.message


def test_key_set_from_python_names_the_key():
    sc = igc.Scenario(SCENARIOS / "paper-simulink.toml")
    with pytest.raises(igc.ScenarioError) as e:
        sc.with_key("gains.k_v", -1.0)
    assert e.value.key == "gains.k_v" and e.value.line is None
    assert e.value.file == str(SCENARIOS / "paper-simulink.toml")
    with pytest.raises(igc.ScenarioError) as e:
        sc.with_key("gains.k_vv", 1.0)
    assert e.value.key == "gains.k_vv"
    with pytest.raises(KeyError):
        sc.with_key("obstacle[3].radius", 1.0)
