"""Robot presets: they fill what the scenario leaves out, explicit keys win, every number has a source
(the same in the code and in docs/robots.md), and a scenario with a preset writes back to itself."""

from pathlib import Path

import pytest

import biotrack
from biotrack.plants.config import KEYS
from biotrack.scenario import Scenario
from biotrack.scenario.presets import PRESETS

DOC = (Path(__file__).parents[2] / "docs" / "robots.md").read_text()


@pytest.mark.parametrize("name", PRESETS)
def test_every_number_has_its_source_in_the_code_and_the_docs(name):
    preset = PRESETS[name]
    for section in ("robot", "plant"):
        for key, value in preset[section].items():
            source = preset["sources"][key]
            assert source and f"`{section}.{key}` | {value:g} " in DOC and source in DOC, key
    assert "UNCONFIRMED" in " ".join(preset["sources"].values()) or name != "jackal"  # the Jackal's torque is not published


@pytest.mark.parametrize("plant", ["kinematic", "limited", "dynamic"])
@pytest.mark.parametrize("name", PRESETS)
def test_a_preset_fills_the_robot_and_the_limits_its_plant_uses(name, plant):
    sc = biotrack.load_scenario("circle-1", {"robot.preset": name, "plant.type": plant})
    preset = PRESETS[name]
    for key, value in preset["robot"].items():
        assert getattr(sc.robot, key) == value
    for key in ("wheel_speed_max", "torque_max"):
        expected = preset["plant"].get(key) if key in KEYS[plant] else None
        assert getattr(sc.plant_config, key) == expected
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert sc.plant.spec.params[1] == preset["robot"]["wheel_radius"]  # the plant moves on the preset's wheels


def test_explicit_keys_win_and_a_new_preset_replaces_the_old():
    sc = biotrack.load_scenario("circle-1", {"robot.preset": "turtlebot3_burger", "robot.mass": 1.4, "plant.type": "dynamic",
                                             "plant.torque_max": 1.0})
    assert (sc.robot.mass, sc.plant_config.torque_max, sc.robot.wheel_radius) == (1.4, 1.0, 0.033)
    waffle = sc.with_overrides({"robot.preset": "turtlebot3_waffle_pi"})
    assert waffle.robot.track_width == 0.287 and waffle.robot.mass == 1.4 and waffle.plant_config.torque_max == 1.0
    assert waffle.plant_config.wheel_speed_max == PRESETS["turtlebot3_waffle_pi"]["plant"]["wheel_speed_max"]


def test_an_unknown_preset_is_refused_naming_the_presets():
    with pytest.raises(ValueError, match="robot.preset must be one of turtlebot3_burger, turtlebot3_waffle_pi, jackal, got 'roomba'"):
        biotrack.load_scenario("circle-1", {"robot.preset": "roomba"})
