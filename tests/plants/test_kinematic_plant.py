"""Disturbances: the plant executes the nominal commands on the true robot; draws are seeded per run."""

import numpy as np
import pytest
from scipy import stats

import biotrack
from biotrack.noise.pcg64 import seed_words
from biotrack.sim import cycle

ALL_ON = {
    "disturbance.wheel_radius_error": 0.1,
    "disturbance.track_width_error": -0.05,
    "disturbance.heading_rate_bias": 0.02,
    "disturbance.process_dof": 4.0,
    "disturbance.measurement_dof": 3.0,
    "disturbance.kick_time": 0.5,
    "disturbance.kick": [0.0, 0.3, 0.2],
    "disturbance.start_std": [0.2, 0.2, 0.1],
    "disturbance.estimate_offset": [0.1, -0.1, 0.05],
}


def test_the_plant_executes_nominal_wheel_speeds_on_the_true_wheels():
    """v_true = (1 + e_R) v and w_true = (1 + e_R) / (1 + e_D) w + bias, integrated by Euler (2.50)."""
    sc = biotrack.load_scenario("circle-1", {"disturbance.wheel_radius_error": 0.1, "disturbance.track_width_error": 0.2,
                                             "disturbance.heading_rate_bias": -0.05, "T": 2.0})
    r = biotrack.simulate(sc)
    p, v, w, dt = r.true_pose[0], r.v[0], r.w[0], r.dt
    v_true, w_true = 1.1 * v, 1.1 / 1.2 * w - 0.05
    np.testing.assert_allclose(p[1:, 0], p[:-1, 0] + v_true * dt * np.cos(p[:-1, 2]), atol=1e-12)
    np.testing.assert_allclose(p[1:, 1], p[:-1, 1] + v_true * dt * np.sin(p[:-1, 2]), atol=1e-12)
    np.testing.assert_allclose(np.unwrap(p[:, 2])[1:], np.unwrap(p[:, 2])[:-1] + w_true * dt, atol=1e-12)
    np.testing.assert_allclose(r.wheel_speeds[0, :, 0], (v - 0.15 * w) / 0.05)  # the commanded, nominal wheel speeds


def test_a_wheel_radius_error_leaves_a_tracking_error_the_nominal_robot_has_not():
    clean = biotrack.simulate("circle-1").metrics().per_run["final_error"][0]
    off = biotrack.simulate(biotrack.load_scenario("circle-1", {"disturbance.wheel_radius_error": 0.1, "disturbance.heading_rate_bias": 0.1}))
    assert off.metrics().per_run["final_error"][0] > 3 * clean


def test_student_t_noise_keeps_the_covariance_and_has_heavy_tails():
    """Multivariate t with nu = 6: each component's variance is R's, its excess kurtosis 6 / (nu - 4) = 3."""
    sc = biotrack.load_scenario("line-noise", {"T": 2.0, "noise.R": [1e-4, 4e-4, 1e-4], "disturbance.measurement_dof": 6.0})
    r = biotrack.simulate(sc, runs=300)
    err = (r.measurement - r.true_pose).reshape(-1, 3)
    np.testing.assert_allclose(err.var(axis=0), [1e-4, 4e-4, 1e-4], rtol=0.1)
    assert np.all(stats.kurtosis(err, axis=0) > 2.0)
    gauss = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 2.0}), runs=300)
    assert np.all(np.abs(stats.kurtosis((gauss.measurement - gauss.true_pose).reshape(-1, 3), axis=0)) < 0.2)


def _open_loop_world(sc, seed, runs, steps):
    """The world of ``sim.cycle`` driven by fixed commands: (true poses, measurements), each (runs, steps + 1, 3)."""
    W = cycle.world(sc)
    n = len(runs)
    states, gens, held = np.empty((n, W.state_size)), np.empty((n, 6, 4), dtype=np.uint64), np.empty((n, 3))
    pose, meas, _, lam = cycle.world_starts(W, seed_words(seed), np.asarray(runs, dtype=np.int64), states, gens, held)
    poses, measurements = [pose], [meas]
    for k in range(steps):
        pose, meas, _ = cycle.world_steps(W, k, (k + 1) * sc.dt, states, np.full(n, 0.5), np.full(n, 0.2), sc.dt, lam, gens, held)
        poses.append(pose)
        measurements.append(meas)
    return np.stack(poses, axis=1), np.stack(measurements, axis=1)


def test_heavy_tails_on_one_noise_leave_the_other_draws_unchanged():
    clean = biotrack.load_scenario("line-noise", {"noise.R": [1e-4, 4e-4, 1e-4]})
    tailed = biotrack.load_scenario("line-noise", {"noise.R": [1e-4, 4e-4, 1e-4], "disturbance.measurement_dof": 3.0})
    p0, z0 = _open_loop_world(clean, 5, [0, 1, 2, 3], 100)
    p1, z1 = _open_loop_world(tailed, 5, [0, 1, 2, 3], 100)
    assert np.array_equal(p0, p1) and not np.array_equal(z0, z1)  # the process noise is the same
    # and the heavy tails are a per-step scale of the same Gaussian draw (paired with the clean run)
    ratio = (z1 - p1)[..., :2] / (z0 - p0)[..., :2]
    np.testing.assert_allclose(ratio, ratio[..., :1] * np.ones(2), rtol=1e-6)


def test_the_kick_moves_the_true_pose_in_the_robot_frame_at_its_time():
    sc = biotrack.load_scenario("circle-1", {"disturbance.kick_time": 5.0, "disturbance.kick": [0.1, 0.3, 0.2], "controller.type": "feedback_linearization"})
    r = biotrack.simulate(sc)
    k = 499  # pose 500 is at t = 5.0
    p, v, w, dt = r.true_pose[0], r.v[0], r.w[0], r.dt
    moved = np.array([p[k, 0] + v[k] * dt * np.cos(p[k, 2]), p[k, 1] + v[k] * dt * np.sin(p[k, 2]), p[k, 2] + w[k] * dt])
    c, s = np.cos(moved[2]), np.sin(moved[2])
    np.testing.assert_allclose(p[k + 1] - moved, [0.1 * c - 0.3 * s, 0.1 * s + 0.3 * c, 0.2], atol=1e-12)
    error = np.hypot(*(p[:, :2] - r.reference[:, :2]).T)
    assert error[k + 1] > 0.25 and error[k] < 0.03 and error[-1] < 0.03  # kicked off the path, and back


def test_the_start_spread_and_the_estimate_offset():
    sc = biotrack.load_scenario("line-noise", {"T": 0.1, "disturbance.start_std": [0.5, 0.2, 0.1], "disturbance.estimate_offset": [1.0, 0.0, 0.5]})
    r = biotrack.simulate(sc, runs=2000)
    start = r.true_pose[:, 0]
    np.testing.assert_allclose(start.mean(axis=0), sc.start, atol=0.03)
    np.testing.assert_allclose(start.std(axis=0), [0.5, 0.2, 0.1], rtol=0.05)
    np.testing.assert_allclose(r.estimate[:, 0] - r.measurement[:, 0], np.broadcast_to([1.0, 0.0, 0.5], (2000, 3)), atol=1e-12)


def test_with_every_disturbance_on_a_batch_equals_its_runs_one_at_a_time():
    sc = biotrack.load_scenario("line-noise", {"T": 1.0, **ALL_ON})
    batch = biotrack.simulate(sc, runs=4, seed=3)
    for i in (0, 3):
        single = biotrack.simulate(sc, runs=[i], seed=3)
        for f in ("true_pose", "measurement", "estimate", "v", "w"):
            assert np.array_equal(getattr(batch, f)[i], getattr(single, f)[0]), f


def test_the_disturbance_section_round_trips(tmp_path):
    sc = biotrack.load_scenario("line-noise", ALL_ON)
    sc.save(tmp_path / "d.toml")
    assert biotrack.load_scenario(tmp_path / "d.toml") == sc
    assert "disturbance" not in biotrack.load_scenario("line-noise").to_dict()  # off: not written


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"disturbance.wheel_radius_error": -1.0}, r"disturbance\.wheel_radius_error is a relative error and must be > -1"),
        ({"disturbance.track_width_error": "big"}, r"disturbance\.track_width_error must be a number"),
        ({"disturbance.measurement_dof": 2.0}, r"disturbance\.measurement_dof must be 0 \(Gaussian\) or .* > 2"),
        ({"disturbance.kick": [0.1, 0.2]}, r"disturbance\.kick must be a pose offset"),
        ({"disturbance.kick": [0.1, 0.2, 0.0]}, r"disturbance\.kick_time must be > 0"),
        ({"disturbance.kick": [0.1, 0.2, 0.0], "disturbance.kick_time": 11.0}, r"disturbance\.kick_time must not exceed T"),
        ({"disturbance.start_std": [0.1, -0.2, 0.0]}, r"disturbance\.start_std .* must not be negative"),
        ({"disturbance.estimate_offset": [1.0, 0.0, 0.0], "filter.type": "none"}, r"disturbance\.estimate_offset .* needs a filter"),
        ({"disturbance.wind": 1.0}, r"disturbance\.wind is not a known key"),
    ],
)
def test_bad_disturbances_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        biotrack.load_scenario("line-noise", overrides)
