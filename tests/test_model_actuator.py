"""The actuator a policy is told: a mapping or a params file's section, checked."""

import json
import math

import pytest

from rip_gym.model.actuator import ACTUATOR_KEYS, get_actuator


def test_a_mapping_gets_every_key_the_missing_ones_zero():
    assert get_actuator({"action_delay": 0.01}) == {"action_delay": 0.01, "torque_lag": 0.0, "sensor_delay": 0.0}


def test_a_params_file_gives_its_actuator_section(tmp_path):
    path = tmp_path / "id.json"
    path.write_text(json.dumps({"params": {}, "actuator": {"torque_lag": 0.02, "sensor_delay": 0.005}}))
    assert get_actuator(str(path)) == {"action_delay": 0.0, "torque_lag": 0.02, "sensor_delay": 0.005}


@pytest.mark.parametrize("value", [-0.001, math.nan, math.inf, "1 ms", True])
def test_a_bad_value_is_named(value):
    with pytest.raises(ValueError, match=r"actuator action_delay \(s\) must be .*>= 0; got"):
        get_actuator({"action_delay": value})


def test_an_unknown_key_names_those_allowed():
    with pytest.raises(ValueError, match="unknown actuator key.*'delay'.*" + ", ".join(ACTUATOR_KEYS)):
        get_actuator({"delay": 0.01})


def test_a_file_without_a_section_or_not_a_file_is_named(tmp_path):
    path = tmp_path / "id.json"
    path.write_text(json.dumps({"params": {}}))
    with pytest.raises(ValueError, match="has no 'actuator' section"):
        get_actuator(path)
    with pytest.raises(ValueError, match="cannot read the params file"):
        get_actuator(str(tmp_path / "none.json"))
    with pytest.raises(ValueError, match="or 'env'; got 'fast'"):
        get_actuator("fast")
