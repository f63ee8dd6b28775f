"""The replay of a robot's log: compiled lanes against the filter objects, against dead reckoning where no
reading is fused, its metrics as defined, and its settings checked where they enter."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.data import mrclam
from biotrack.data import replay as replays
from biotrack.data.figures import dead_reckoning

EXCERPT = Path(__file__).parents[1] / "data" / "mrclam_excerpt"


@pytest.fixture(scope="module")
def dataset():
    return mrclam.load(EXCERPT)


@pytest.fixture(scope="module")
def short(tmp_path_factory, dataset):
    """30 s of both robots: short enough for the filter objects."""
    out = tmp_path_factory.mktemp("cut") / "MRCLAM_Dataset6"
    mrclam.write_excerpt(dataset, out, [1, 2], 40, 30)
    return mrclam.load(out)


@pytest.mark.parametrize("kind", ["ukf", "ekf"])
def test_the_compiled_lanes_give_the_objects_numbers(short, kind):
    s = {"filter.type": kind, "replay.command_lag": 0.25, "replay.command_scale": [0.95, 0.9]}
    fast, slow = replays.replay(short, None, s), replays.replay(short, None, s, compiled=False)
    for a, b in zip(fast.runs, slow.runs):
        assert a.robot == b.robot and len(a.times) > 1000
        assert np.abs(a.estimate - b.estimate).max() < 1e-9
        assert np.abs(a.covariance - b.covariance).max() < 1e-12
        assert (a.readings_used, a.readings_rejected) == (b.readings_used, b.readings_rejected) and a.readings_used > 20


def test_many_settings_and_robots_in_one_call_are_each_alone(short):
    groups = [{"filter.type": "ukf"}, {"filter.type": "ekf", "sensor.range_std_slope": 0.05}, {"filter.Q": [1e-5, 1e-5, 1e-4]}]
    together = replays.replay(short, None, groups)
    for i, g in enumerate(groups):
        for n in (1, 2):
            alone = replays.replay(short, [n], g).runs[0]
            both = together.run(n, i)
            assert np.array_equal(alone.estimate, both.estimate) and np.array_equal(alone.covariance, both.covariance)


def test_with_no_reading_fused_the_estimate_is_dead_reckoning(short):
    """A gate that refuses every reading: the EKF predicts alone (its mean the Euler unicycle with the scaled,
    lagged commands; the UKF's mean would also carry the spread's second-order terms), which
    ``dead_reckoning`` computes another way (cumulative sums)."""
    s = {"filter.type": "ekf", "replay.command_lag": 0.2, "replay.command_scale": [0.9, 1.1], "filter.gate_probability": 1e-9}
    r = replays.replay(short, [2], s).runs[0]
    assert r.readings_used == 0 and r.readings_rejected > 20
    log = short.robot(2)
    stamps = np.union1d(r.times, log.readings[log.readings[:, 0] >= r.start, 0])  # the filter predicts to each reading too (Euler splits)
    dr = dead_reckoning(log, stamps, (0.9, 1.1), 0.2, r.start)[np.isin(stamps, r.times)]
    assert np.abs(r.estimate[:, :2] - dr).max() < 1e-9
    assert np.all(np.diff(np.linalg.eigvalsh(r.covariance[:, :2, :2])[:, 1]) >= -1e-15)  # P only grows


def test_the_metrics_are_as_defined(dataset):
    r = replays.replay(dataset, [1]).runs[0]
    m = r.metrics()
    e = r.estimate - r.truth
    e[:, 2] = (e[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert m["position_rmse"] == pytest.approx(math.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))
    assert m["heading_rmse"] == pytest.approx(math.sqrt(np.mean(e[:, 2] ** 2)))
    assert m["max_position_error"] == pytest.approx(np.hypot(e[:, 0], e[:, 1]).max())
    nees = [ek @ np.linalg.solve(Pk, ek) for ek, Pk in zip(e, r.covariance)]
    assert m["nees"] == pytest.approx(np.mean(nees))
    inside = [ek[:2] @ np.linalg.solve(Pk[:2, :2], ek[:2]) <= 5.991464547107979 for ek, Pk in zip(e, r.covariance)]
    assert m["inside_95"] == pytest.approx(np.mean(inside))
    log = dataset.robot(1)
    assert m["readings_used"] + m["readings_rejected"] == len(log.readings)
    assert r.times[0] > r.start >= log.commands[0, 0] and np.all(np.diff(r.times) > 0)
    assert np.allclose(r.truth, log.groundtruth[np.isin(log.groundtruth[:, 0], r.times), 1:])


def test_the_defaults_localise_the_excerpt(dataset):
    """The shipped settings (chosen on all of Dataset 6, which holds this excerpt) on its 120 s."""
    m = biotrack.replay(dataset).metrics()["mean"]
    assert m["position_rmse"] < 0.2 and m["heading_rmse"] < 0.1
    assert 1.0 < m["nees"] < 6.0 and m["inside_95"] > 0.8


@pytest.mark.parametrize("kind", ["srukf", "adaptive_ukf", "particle"])
def test_every_filter_kind_replays(short, kind):
    r = replays.replay(short, [2], {"filter.type": kind, **({"filter.particles": 300} if kind == "particle" else {})})
    m = r.metrics()["mean"]
    assert np.isfinite(r.runs[0].estimate).all()
    assert m["position_rmse"] < 0.3 and m["readings_used"] > 20


@pytest.mark.parametrize("key, value, message", [
    ("replay.command_lag", -1.0, r"replay.command_lag must be a time in \[0, 10\] s"),
    ("replay.command_scale", [1.0], r"replay.command_scale must be \[s_v, s_w\]"),
    ("replay.speed", 1.0, r"replay.speed is no key of replay"),
    ("sensor.type", "pose", r"sensor.type must be 'landmarks'"),
    ("filter.type", "none", r"filter.type must name a filter a replay runs"),
    ("filter.type", "svsf", r"the SVSF needs the full state measured"),
    ("filter.gate_probability", 2.0, r"filter.gate_probability must be a probability"),
])
def test_bad_settings_are_refused_naming_the_key(dataset, key, value, message):
    with pytest.raises(ValueError, match=message):
        replays.replay(dataset, [1], {key: value})


def test_the_cli_prints_json_per_robot_and_their_mean(short, tmp_path):
    res = CliRunner().invoke(main, ["replay", str(short.path), "--json", "--filter", "ukf", "--filter", "ekf", "--plot", str(tmp_path / "r.png")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert [f["filter"] for f in doc["filters"]] == ["ukf", "ekf"]
    for f in doc["filters"]:
        assert [r["robot"] for r in f["robots"]] == [1, 2]
        assert set(replays.METRICS) <= set(f["mean"]) and set(replays.METRICS) <= set(f["robots"][0])
        assert f["mean"]["position_rmse"] == pytest.approx(np.mean([r["position_rmse"] for r in f["robots"]]))
    assert (tmp_path / "r.png").stat().st_size > 10_000
    res = CliRunner().invoke(main, ["replay", str(short.path), "--robot", "2"])
    assert res.exit_code == 0 and "mean" in res.output and max(map(len, res.output.splitlines())) <= 80


@pytest.mark.parametrize("args, message", [
    (["--robot", "x"], "--robot must be a robot's number"),
    (["--robot", "4"], "robot must be one of 1, 2"),
    (["--filter", "kalman"], "--filter must be one of"),
    (["--set", "filter.Q=-1"], "filter.Q"),
])
def test_the_cli_refuses_bad_options_with_exit_2(short, args, message):
    res = CliRunner().invoke(main, ["replay", str(short.path), *args])
    assert res.exit_code == 2 and message in res.output, res.output


def test_the_cli_animates_a_robot_frame_by_frame_of_the_log(short, tmp_path):
    from PIL import Image

    gif = tmp_path / "r.gif"
    res = CliRunner().invoke(main, ["replay", str(short.path), "--robot", "2", "--animate", str(gif), "--fps", "5", "--speed", "6"])
    assert res.exit_code == 0 and f"wrote {gif}" in " ".join(res.output.split()), res.output
    run = replays.replay(short, [2]).runs[0]
    span = run.times[-1] - run.times[0]
    with Image.open(gif) as im:
        assert abs(im.n_frames - (span * 5 / 6 + 1)) <= 1  # a frame each 6 / 5 s of the log, its first and last stamps
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert last.shape[1] > 600 and last.std() > 10  # drawn, not blank
    for args, message in ((["--animate", str(tmp_path / "r.avi")], "--animate: an animation is written as .gif or .mp4"),
                          (["--animate", str(gif)], "exists; pass --force"), (["--animate", str(gif), "--speed", "0"], "--speed")):
        res = CliRunner().invoke(main, ["replay", str(short.path), *args])
        assert res.exit_code == 2 and message in res.output, res.output


def test_to_dataframe_has_a_row_per_stamp(short):
    import pandas as pd

    r = replays.replay(short, None, [{"filter.type": "ukf"}, {"filter.type": "ekf"}])
    df = r.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == 2 * sum(len(x.times) for x in r.runs[:2])
    assert set(df["filter"]) == {"ukf", "ekf"} and set(df["robot"]) == {1, 2}


def test_tune_chooses_on_one_robot_and_replays_another(short, tmp_path):
    out = tmp_path / "tuned.toml"
    res = CliRunner().invoke(main, ["replay", str(short.path), "--robot", "2", "--tune", str(short.path), "--tune-robots", "1",
                                    "--samples", "8", "--filter", "ekf", "--save-settings", str(out), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output.splitlines()[-1])
    assert [r["robot"] for r in doc["robots"]] == [2] and doc["filter"] == "ekf"
    overrides, left = replays.settings_file(out)
    assert not left and overrides["filter.type"] == "ekf" and "chosen by biotrack's tune on MRCLAM_Dataset6, robots 1" in out.read_text()
    again = replays.replay(short, [2], overrides).metrics()["robots"][0]
    assert again["position_rmse"] == pytest.approx(doc["robots"][0]["position_rmse"])
    res = CliRunner().invoke(main, ["replay", str(short.path), "--tune", str(short.path), "--samples", "8"])
    assert res.exit_code == 2 and "chosen on the robots they are judged on (1, 2)" in res.output


def test_tune_holds_the_motion_identify_fits_and_the_keys_it_is_given(dataset):
    from biotrack.data.tune import identified_motion, tune

    motion = identified_motion(dataset, [1])
    assert set(motion) == {"replay.command_scale", "replay.command_lag"} and 0.8 < motion["replay.command_scale"][0] < 1.1
    held = tune(dataset, [1], 8)
    assert all(c[key] == motion[key] for c, _ in held.candidates for key in motion)
    assert {key: held.overrides[key] for key in motion} == motion
    searched = tune(dataset, [1], 8, motion="search")
    assert len({c["replay.command_lag"] for c, _ in searched.candidates}) > 1
    given = tune(dataset, [1], 8, base={"replay.command_lag": 0.1, "sensor.range_std_slope": 0.02})  # the user's keys are not searched
    assert all(c["replay.command_lag"] == 0.1 and c["sensor.range_std_slope"] == 0.02 for c, _ in given.candidates)
    assert all(c["replay.command_scale"] == motion["replay.command_scale"] for c, _ in given.candidates)
    with pytest.raises(ValueError, match="motion must be one of 'identify', 'search'"):
        tune(dataset, [1], 8, motion="fit")


def test_the_commands_tune_motion_offers_the_motions_tune_takes():
    from biotrack.data.tune import MOTION

    (option,) = [p for p in main.commands["replay"].params if p.name == "tune_motion"]
    assert tuple(option.type.choices) == MOTION and option.default == MOTION[0]


def test_tune_searches_the_motion_where_the_log_is_too_short_to_identify_it(dataset, tmp_path):
    out = tmp_path / "MRCLAM_Dataset6"
    mrclam.write_excerpt(dataset, out, [1], 40, 4)
    tiny = mrclam.load(out)
    from biotrack.data.tune import tune

    with pytest.warns(RuntimeWarning, match="the command scale and lag are searched, not identified"):
        result = tune(tiny, [1], 8)
    assert len({c["replay.command_lag"] for c, _ in result.candidates}) > 1
