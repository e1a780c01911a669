"""Policy specs, ``NAME:KEY=VALUE``: parsed, checked before anything runs, and kept apart in the cache."""

import pytest

from rip_gym.cli.main import main
from rip_gym.evaluation import compare as cmp
from rip_gym.policies.registry import PolicySpec, parse_policy_spec, parse_policy_specs, split_policy_specs
from said import said_lines

NESTED = "energy:params.m2=0.05:release=0.4"
CAPTURE = "energy:capture={'angle': 0.3, 'rate': 20.0}"


@pytest.mark.parametrize(
    "text, spec",
    [
        ("lqr", PolicySpec("lqr", "lqr", {})),
        (" nmpc:release=0.5 ", PolicySpec("nmpc:release=0.5", "nmpc", {"release": 0.5})),
        (NESTED, PolicySpec(NESTED, "energy", {"params": {"m2": 0.05}, "release": 0.4})),
        (CAPTURE, PolicySpec(CAPTURE, "energy", {"capture": {"angle": 0.3, "rate": 20.0}})),
        ("sac:path=models/sac.zip", PolicySpec("sac:path=models/sac.zip", "sac", {"path": "models/sac.zip"})),
    ],
)
def test_a_spec_is_a_name_and_literal_arguments(text, spec):
    assert parse_policy_spec(text) == spec


def test_commas_and_colons_inside_a_literal_do_not_split():
    text = "nmpc:release=0.5, lqr,energy:capture={'angle': 0.3, 'rate': 20.0},nmpc-alone:name='a,b:c',"
    assert split_policy_specs(text) == [
        "nmpc:release=0.5", "lqr", "energy:capture={'angle': 0.3, 'rate': 20.0}", "nmpc-alone:name='a,b:c'"
    ]  # fmt: skip
    assert parse_policy_spec("nmpc-alone:name='a,b:c'").kwargs == {"name": "a,b:c"}


@pytest.mark.parametrize(
    "specs, message",
    [
        ([":release=1"], "has no name; allowed: NAME or NAME:KEY=VALUE"),
        (["nmpc:release"], "takes KEY=VALUE (e.g. nmpc:release=0.5"),
        (["nmpc:release=1:release=2"], "gives release twice"),
        (["nope"], "unknown policies ['nope']; allowed: ["),
        (
            ["nmpc:horizon=0.3"],
            "unexpected keyword argument 'horizon'; allowed: params, swing_up, balancer, capture",
        ),
        (["lqr:saturation=0.2", "lqr:saturation=0.20"], "policy 'lqr:saturation=0.20' is given twice"),
    ],
)
def test_bad_specs_are_refused_with_what_is_allowed(specs, message):
    with pytest.raises(ValueError) as err:
        parse_policy_specs(specs)
    assert message in str(err.value)


def test_compare_refuses_an_unknown_argument_before_it_runs(tmp_path):
    with pytest.raises(ValueError, match="'lqr' .* does not take these arguments"):
        cmp.compare(["zero", "lqr:gain=2"], {"nominal": {}}, [0], workers=1, out=tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "policies, message",
    [
        ("lqr:gain=2", "does not take these arguments: got an unexpected keyword argument 'gain'"),
        ("lqr:torque_max", "--policies: policy spec 'lqr:torque_max' takes KEY=VALUE"),
    ],
)
def test_compare_command_refuses_a_bad_spec_in_one_line(policies, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["compare", "--policies", policies, "--out", "out"]) == 2
    err = capsys.readouterr().err
    assert len(said_lines(err)) == 1 and message in err
    assert not (tmp_path / "out").exists()


def test_variants_of_a_policy_are_rows_of_their_own_and_cached_apart(tmp_path):
    scenarios = {"short": {"max_episode_steps": 60}}
    specs = ["lqr", "lqr:saturation=0.2"]
    results = cmp.compare(specs, scenarios, [0], workers=1, out=tmp_path, progress=False)
    assert [r["policy"] for r in results] == specs
    assert results[0]["aggregate"]["max_abs_torque"] > results[1]["aggregate"]["max_abs_torque"]
    assert len(list((tmp_path / "cache").glob("*.json"))) == 2
    keys = [cmp.Task(s, "short", scenarios["short"], (0,)).settings() for s in specs]
    assert [k["policy_kwargs"] for k in keys] == [{}, {"saturation": 0.2}]
