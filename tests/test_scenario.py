"""Scenario files: every one loads and is registered; bad files and bad arguments name the problem."""

import re

import pettingzoo
import pytest
import yaml

import omniform_env
from omniform_env.env.registration import TASKS
from omniform_env.sim.scenario import DEFAULTS, ScenarioError, load_scenario, parse_scenario, scenario_files


def test_shipped_scenarios_exist():
    assert {"v_formation", "column", "wedge", "random_leader"} <= set(scenario_files())


def test_every_scenario_file_is_registered():
    registered = set(pettingzoo.parallel_registry)
    for name, path in scenario_files().items():
        sc = load_scenario(name)
        assert sc.task_id in TASKS and TASKS[sc.task_id] == name
        assert f"omniform_env/{sc.task_id}" in registered, path
        assert re.fullmatch(r"[A-Za-z]+-v\d+", sc.task_id)


def test_v_formation_is_the_papers():
    sc = load_scenario("v_formation")
    assert (sc.k1, sc.k2) == (2.5, 1.76)
    assert [f.r_d for f in sc.followers] == pytest.approx([2**-0.5, 2**-0.5])
    assert [f.alpha_d for f in sc.followers] == pytest.approx([0.5235987755982988, -0.5235987755982988])
    assert sc.leaders[0].schedule == ((0.0, 0.5, 0.0), (10.0, 0.5, 0.1), (88.0, 0.5, 0.0))
    assert sc.duration == 120.0 and sc.z_ground == -1.0 and not sc.actuator_limits
    assert [f.init_slot_of for f in sc.followers] == ["follower_1", "follower_0"]


def test_optional_keys_take_the_scenario_field_defaults():
    """Each default is declared once, on the Scenario field; a file that omits the key gets it."""
    sc = parse_scenario({"name": "m", "id": "M-v0", "dt": 0.1, "duration": 1.0, "leaders": [{"schedule": [
        {"t": 0.0, "v": 0.5, "omega": 0.0}]}], "followers": [{"follows": "leader_0", "r_d": 0.5, "alpha_d": 0.3}]})
    assert {k: getattr(sc, k) for k in DEFAULTS} == {**DEFAULTS, "source": "<dict>"}
    expected = (-1.0, 0.9, 2.5, 1.76, True, "oracle")
    assert (sc.z_ground, sc.r_max, sc.k1, sc.k2, sc.actuator_limits, sc.obs_mode) == expected
    assert sc.leaders[0].pose == (0.0, 0.0, 0.0)


def test_column_is_a_chain_and_wedge_has_four():
    col = load_scenario("column")
    assert [f.follows for f in col.followers] == ["leader_0", "follower_0", "follower_1"]
    assert len(load_scenario("wedge").followers) >= 4
    rl = load_scenario("random_leader")
    assert rl.leaders[0].schedule is None and rl.actuator_limits


def write(tmp_path, data):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def base():
    return yaml.safe_load(scenario_files()["v_formation"].read_text())


@pytest.mark.parametrize("mutate, pattern", [
    (lambda d: d.update(dtt=0.1), r"unknown key dtt"),
    (lambda d: d["camera"].update(zground=-1), r"unknown key camera\.zground"),
    (lambda d: d["camera"].update(z_ground=1.0), r"camera\.z_ground must be < 0"),
    (lambda d: d.update(dt=-0.1), r"dt must be > 0"),
    (lambda d: d.update(dt="fast"), r"dt must be a number"),
    (lambda d: d["followers"][1].update(follows="leader_7"), r"followers\[1\]\.follows names unknown robot 'leader_7'"),
    (lambda d: d["followers"][0].update(r_d=1.5), r"followers\[0\]\.r_d must be <"),
    (lambda d: d["followers"][0].pop("r_d"), r"missing required key followers\[0\]\.r_d"),
    (lambda d: d["followers"][0].update(alpha_d=0.3), r"followers\[0\] needs exactly one of alpha_d"),
    (lambda d: d["followers"][0].update(alpha_d_deg=90.0), r"followers\[0\].*x = r_d cos\(alpha_d\) ~ 0"),
    (lambda d: d["leaders"][0]["schedule"][1].update(t=0.0), r"leaders\[0\]\.schedule\[1\]\.t must increase"),
    (lambda d: d["leaders"][0]["schedule"][0].update(omegaa=0.0), r"unknown key leaders\[0\]\.schedule\[0\]\.omegaa"),
    (lambda d: d["actuators"].update(limits="yes"), r"actuators\.limits must be true or false"),
    (lambda d: d.update(duration=120.01), r"duration must be a whole number of steps"),
    (lambda d: d["followers"][0].update(follows="follower_1") or d["followers"][1].update(follows="follower_0"),
     r"cycle"),
    (lambda d: d.pop("leaders"), r"missing required key leaders"),
])
def test_bad_scenario_files_name_the_problem(tmp_path, base, mutate, pattern):
    mutate(base)
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(write(tmp_path, base))


def test_invalid_yaml_and_missing_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("dt: [1, 2\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nothing.yaml")


def test_make_accepts_names_ids_paths_and_overrides(tmp_path, base):
    assert omniform_env.make("v_formation").scenario.name == "v_formation"
    assert omniform_env.make("VFormation-v0").scenario.name == "v_formation"
    assert omniform_env.make("omniform_env/Wedge-v0").scenario.name == "wedge"
    env = omniform_env.make("v_formation", dt=0.1, actuators={"limits": True})
    assert env.scenario.dt == 0.1 and env.scenario.actuator_limits and env.scenario.v_max == 2.0
    base["name"] = "mine"
    assert omniform_env.make(str(write(tmp_path, base))).scenario.name == "mine"
    env = pettingzoo.make("parallel", "omniform_env/VFormation-v0", dt=0.1)
    assert env.scenario.dt == 0.1


@pytest.mark.parametrize("call, pattern", [
    (lambda: omniform_env.make("v_formaton"), r"unknown task 'v_formaton'"),
    (lambda: omniform_env.make("v_formation", dtt=0.1), r"unknown key dtt"),
    (lambda: omniform_env.make("v_formation", actuators={"vmax": 1}), r"unknown key actuators\.vmax"),
    (lambda: omniform_env.make("v_formation", obs_mode="xray"), r"unknown obs_mode 'xray'"),
    (lambda: omniform_env.make("v_formation", render_mode="ascii"), r"unknown render_mode 'ascii'"),
    (lambda: omniform_env.make("v_formation", sensor={"bogus_knob": 1}), r"sensor\.bogus_knob"),
    (lambda: omniform_env.make("v_formation", sensor={"window": 0}), r"sensor\.window"),
    (lambda: pettingzoo.make("parallel", "omniform_env/VFormation-v0", dt=0), r"dt must be > 0"),
])
def test_bad_make_arguments_name_the_problem(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()
