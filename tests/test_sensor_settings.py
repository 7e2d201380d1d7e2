"""The sensor block's typed settings: flags as booleans, the pixel estimate by name, upper bounds, checked at load."""

import pytest

from omniform_env import make
from omniform_env.sim.scenario import ScenarioError, load_scenario
from omniform_env.vision.config import FLAGS, PIXEL_ESTIMATE_NAMES, ROW_ORDER_NAMES, UPPER_BOUNDS, SensorConfig


@pytest.mark.parametrize("key", FLAGS)
def test_flags_take_yaml_booleans_and_the_old_numbers(key):
    assert getattr(SensorConfig.from_dict({key: True}), key) == 1
    assert getattr(SensorConfig.from_dict({key: False}), key) == 0
    assert getattr(SensorConfig.from_dict({key: 0}), key) == 0 and getattr(SensorConfig.from_dict({key: 1.0}), key) == 1
    for bad in (2, -1, "yes"):
        with pytest.raises(ValueError, match=f"sensor.{key} must be"):
            SensorConfig.from_dict({key: bad})


def test_the_pixel_estimate_takes_its_names_and_the_old_numbers():
    for number, name in enumerate(PIXEL_ESTIMATE_NAMES):
        assert SensorConfig.from_dict({"image_pixel_estimate": name}).image_pixel_estimate == number
        assert SensorConfig.from_dict({"image_pixel_estimate": number}).image_pixel_estimate == number
    assert PIXEL_ESTIMATE_NAMES == ("centroid", "flow", "target")
    for bad in ("marker", 3, True):
        with pytest.raises(ValueError, match=r"sensor.image_pixel_estimate must be one of centroid, flow, target"
                                             r"|sensor.image_pixel_estimate must be a finite number"):
            SensorConfig.from_dict({"image_pixel_estimate": bad})


def test_the_row_order_takes_its_names_and_numbers_and_names_a_bad_one():
    assert ROW_ORDER_NAMES == ("tracks", "shuffled")
    assert SensorConfig.from_dict({}).row_order == 0                             # track slots by default
    for number, name in enumerate(ROW_ORDER_NAMES):
        assert SensorConfig.from_dict({"row_order": name}).row_order == number
        assert SensorConfig.from_dict({"row_order": number}).row_order == number
    with pytest.raises(ValueError, match=r"sensor\.row_order must be one of tracks, shuffled \(or 0, 1\), "
                                         r"got 'random'"):
        SensorConfig.from_dict({"row_order": "random"})
    with pytest.raises(ValueError, match=r"sensor\.row_order must be one of tracks, shuffled \(or 0, 1\), got 2"):
        SensorConfig.from_dict({"row_order": 2})
    with pytest.raises(ScenarioError, match=r"sensor\.row_order must be one of tracks, shuffled"):
        load_scenario("v_formation", sensor={"row_order": "sorted"})


@pytest.mark.parametrize("key", sorted(UPPER_BOUNDS))
def test_each_size_has_an_upper_bound_named_in_the_message(key):
    bound, why = UPPER_BOUNDS[key]
    assert getattr(SensorConfig.from_dict({key: bound}), key) == bound          # the bound itself is allowed
    over = bound * 2 if isinstance(bound, int) else bound * 1.5
    with pytest.raises(ValueError, match=rf"sensor\.{key} must be <= {bound} \(.+\), got {over!r}"):
        SensorConfig.from_dict({key: over})
    assert why


def test_the_sizes_the_task_names_are_bounded():
    assert {"max_features", "window", "texture_density", "robot_points", "n_hypotheses", "image_size"} \
        <= set(UPPER_BOUNDS)
    with pytest.raises(ValueError, match=r"sensor\.max_features must be <= 16384"):
        SensorConfig.from_dict({"max_features": 1e8})


def test_load_scenario_validates_the_sensor_block_and_keeps_it_as_written():
    with pytest.raises(ScenarioError, match=r"sensor\.window must be <= 64"):
        load_scenario("v_formation", sensor={"window": 1000})
    with pytest.raises(ScenarioError, match="unknown key sensor.bogus"):
        load_scenario("v_formation", sensor={"bogus": 1})
    with pytest.raises(ScenarioError, match=r"v_formation.yaml: sensor\.compiled_pipeline must be 0 or 1"):
        load_scenario("v_formation", sensor={"compiled_pipeline": 2})
    sc = load_scenario("v_formation", sensor={"compiled_pipeline": False, "image_pixel_estimate": "centroid"})
    assert sc.sensor == {"compiled_pipeline": False, "image_pixel_estimate": "centroid"}


def test_a_boolean_flag_reaches_the_environment():
    env = make("v_formation", obs_mode="segmented", sensor={"compiled_pipeline": False})
    assert env.batch.obs_model.pipeline.compiled is False
    env = make("v_formation", obs_mode="segmented", sensor={"compiled_pipeline": True})
    assert env.batch.obs_model.pipeline.compiled == env.world.backend.compiled
