"""Every key of a scenario is checked whichever component reads it, and a key that nothing in the scenario
reads is said: a warning naming the key and what would read it (an unknown key stays an error)."""

import warnings

import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.scenario import READERS, IgnoredKeyWarning


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("filter.particles", 0, "filter.particles must be an integer >= 2"),
        ("filter.resample_threshold", 2.0, "filter.resample_threshold must be in"),
        ("filter.likelihood", "cauchy", "filter.likelihood must be one of"),
        ("filter.dof", -1.0, "filter.dof must be a finite number > 0"),
        ("filter.psi", -325.0, "filter.psi must be one width > 0 or 3 widths > 0"),
        ("filter.psi", [1.0, 2.0], "filter.psi must be one width > 0 or 3 widths > 0"),
        ("filter.gamma", 1.0, r"filter.gamma must be in \[0, 1\)"),
        ("filter.layer", "thick", "filter.layer must be one of"),
        ("filter.adapt", "P", "filter.adapt must be one of"),
        ("filter.forgetting", 1.0, r"filter.forgetting must be in \(0, 1\)"),
    ],
)
@pytest.mark.parametrize("filter_type", ["none", "ukf"])
def test_a_filter_key_is_checked_whichever_filter_runs(filter_type, key, value, rule):
    with pytest.raises(ValueError, match=rf"^scenario 'line-4': {rule}"):
        biotrack.load_scenario("line-4", {"filter.type": filter_type, "noise.R": 1e-4, key: value})


@pytest.mark.parametrize(
    ("latency", "rule"),
    [
        (10**8, r"plant.latency must be at most 1e6 in magnitude \(a command latency in control steps"),
        (4_600_000_000_000_000_000, r"plant.latency must be at most 1e6 in magnitude"),
        (1001, r"plant.latency must be at most the run's 1000 steps \(T / dt\)"),
    ],
)
def test_a_latency_beyond_its_bound_or_the_run_is_refused_naming_it(latency, rule):
    with pytest.raises(ValueError, match=rule):
        biotrack.load_scenario("line-4", {"plant.type": "limited", "plant.latency": latency})
    assert biotrack.load_scenario("line-4", {"plant.type": "limited", "plant.latency": 1000}).plant.latency == 1000


def test_the_memory_check_counts_the_commands_in_flight():
    from biotrack.runtime import resources

    sc = biotrack.load_scenario("line-4", {"plant.type": "limited", "plant.latency": 1000})
    base = biotrack.load_scenario("line-4", {"plant.type": "limited"})
    assert resources.estimate(sc, 1000) - resources.estimate(base, 1000) == 1000 * 8 * 2 * 1000


def _ignored(overrides, name="line-4"):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        biotrack.load_scenario(name, overrides)
    return [str(w.message) for w in caught if issubclass(w.category, IgnoredKeyWarning)]


@pytest.mark.parametrize(
    ("overrides", "said"),
    [
        ({"controller.C1": 2.0}, "controller.C1 changes nothing: it is read by the 'backstepping' controller, and this "
                                 "scenario's controller.type is 'bioinspired'"),
        ({"controller.C1": 1.0}, "controller.C1 changes nothing"),  # set, even at its default
        ({"controller.type": "backstepping", "controller.A": 5.0}, "controller.A changes nothing: it is read by the 'bioinspired' controller"),
        ({"controller.K_X": 2.0}, "controller.K_X changes nothing: it is read by the 'sliding_mode' controller"),
        ({"controller.type": "sliding_mode", "controller.boundary_layer": 0.2},
         "controller.boundary_layer changes nothing: it is read with controller.switching = 'saturation' only"),
        ({"filter.particles": 100}, "filter.particles changes nothing: it is read by the 'particle' filter, and this scenario's filter.type is 'none'"),
        ({"filter.Q": 1e-6}, "filter.Q changes nothing: it is read by every filter, and this scenario's filter.type is 'none'"),
        ({"filter.type": "ekf", "noise.R": 1e-4, "filter.kappa": 2.0},
         "filter.kappa changes nothing: it is read by the 'ukf', 'srukf' and 'adaptive_ukf' filters"),
        ({"filter.type": "ukf", "noise.R": 1e-4, "filter.alpha": 0.5}, "filter.alpha changes nothing: it is read with filter.points = 'merwe' only"),
        ({"robot.mass": 10.0}, "robot.mass changes nothing: the body is read by the 'dynamic' and 'mujoco' plants, and this "
                               "scenario's plant.type is 'kinematic'"),
        ({"plant.type": "limited", "robot.yaw_inertia": 1.0}, "robot.yaw_inertia changes nothing"),
        ({"odometry.noise": [1e-4, 1e-4]}, "odometry.noise changes nothing: it is read by a filter that predicts with the odometry"),
    ],
)
def test_a_key_that_nothing_in_the_scenario_reads_is_a_warning_naming_what_reads_it(overrides, said):
    messages = _ignored(overrides)
    assert len(messages) == 1 and said in messages[0], messages
    assert messages[0].startswith("scenario 'line-4': ")


@pytest.mark.parametrize(
    "overrides",
    [
        {"controller.type": "backstepping", "controller.C1": 2.0},
        {"controller.C2": 3.0, "controller.B": 2.0},
        {"filter.type": "ukf", "noise.R": 1e-4, "filter.points": "merwe", "filter.alpha": 0.5, "filter.kappa": 0.0},
        {"filter.type": "particle", "noise.Q": 1e-6, "noise.R": 1e-4, "filter.likelihood": "student_t", "filter.dof": 3.0},
        {"plant.type": "dynamic", "robot.mass": 10.0},
        {"robot.preset": "turtlebot3_burger"},  # the preset's body is not the user's: nothing to say on a kinematic plant
        {"filter.type": "ukf", "noise.R": 1e-4, "filter.input": "odometry", "odometry.lag": 0.02},
    ],
)
def test_keys_that_are_read_say_nothing(overrides):
    assert _ignored(overrides) == []


def test_a_section_replaced_whole_decides_for_the_keys_it_holds():
    """The report's pose-sensor arm of ``create-line`` replaces the filter section with no filter: the file's
    odometry (read by its filter, which predicts with it) is not the file's fault, as with ``filter.input`` set."""
    pose = {"sensor": {"type": "pose"}, "noise.R": 1e-4}
    assert _ignored({**pose, "filter": {"type": "none"}}, "create-line") == []
    assert _ignored({"filter.input": "command"}, "create-line") == []
    assert len(_ignored({**pose, "filter": {"type": "none"}, "odometry.lag": 0.1}, "create-line")) == 1  # set by the caller: said


def test_shipped_scenarios_and_what_show_writes_load_without_a_word():
    for name in biotrack.shipped_scenarios():
        assert _ignored({}, name) == [], name
        doc = biotrack.load_scenario(name).to_dict()  # every key of the law and the filter, at its value
        with warnings.catch_warnings():
            warnings.simplefilter("error", IgnoredKeyWarning)
            biotrack.Scenario.from_dict(doc)


def test_a_file_that_sets_an_ignored_key_warns_and_one_that_names_no_component_is_refused(tmp_path):
    sc = biotrack.load_scenario("line-4")
    doc = sc.to_toml()
    ignored = tmp_path / "ignored.toml"
    ignored.write_text(doc.replace("C1 = 1.0", "C1 = 2.0"))
    with pytest.warns(IgnoredKeyWarning, match=r"^scenario file '.*ignored.toml': controller.C1 changes nothing"):
        biotrack.load_scenario(ignored)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text(doc.replace("C1 = 1.0", "C9 = 2.0"))
    with pytest.raises(ValueError, match=r"controller.C9 is not a known key"):
        biotrack.load_scenario(unknown)


def test_with_overrides_warns_for_the_keys_it_sets():
    sc = biotrack.load_scenario("circle-1")
    with pytest.warns(IgnoredKeyWarning, match="controller.C1 changes nothing"):
        sc.with_overrides({"controller.C1": 3.0})


def test_every_type_of_a_section_has_its_readers():
    from biotrack.scenario import ControllerConfig, FilterConfig

    assert set(READERS["controller"]) == set(ControllerConfig.TYPES)
    assert set(READERS["filter"]) == set(FilterConfig.TYPES)


def test_the_cli_prints_the_warning_on_one_line_and_runs():
    out = CliRunner().invoke(main, ["show", "line-4", "--set", "controller.C1=2.0"])
    assert out.exit_code == 0, out.output
    warning = [line for line in out.stderr.splitlines() if line.startswith("warning: ")]
    assert warning == ["warning: scenario 'line-4': controller.C1 changes nothing: it is read by the 'backstepping' "
                       "controller, and this scenario's controller.type is 'bioinspired'"], out.stderr
    assert "C1 = 2.0" in out.stdout
