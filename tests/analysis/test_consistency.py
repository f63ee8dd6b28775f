"""Consistency: with matched Q and R the filters' NEES and NIS over 100 Monte Carlo runs sit in their chi-square
intervals (fixed seeds); a mismatched filter does not; the innovation is the one the update used."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints
from filterpy.kalman import UnscentedKalmanFilter as FPUKF
from scipy.stats import chi2

import biotrack
from biotrack.estimation import StepStatus


@pytest.fixture(scope="module")
def runs():
    """100 runs of the thesis's noisy experiments with the filter's Q and R those of the noise (seed 1)."""
    cases = {
        ("line-noise", "ukf"): {},
        ("circle-noise", "ukf"): {},
        ("circle-noise", "ekf"): {"filter.type": "ekf", "T": 5.0},
    }
    return {key: biotrack.simulate(biotrack.load_scenario(key[0], over), runs=100, seed=1).consistency() for key, over in cases.items()}


@pytest.mark.parametrize("key", [("line-noise", "ukf"), ("circle-noise", "ukf"), ("circle-noise", "ekf")], ids="-".join)
def test_nees_and_nis_over_100_runs_lie_in_the_chi_square_intervals(runs, key):
    c = runs[key]
    assert c.runs == 100 and c.nees.dof == 3 and c.nis.dof == 3
    # the 95% interval of the mean of 100 chi-square(3) values: chi2(300) / 100
    np.testing.assert_allclose([c.nees.lower[0], c.nees.upper[0]], [2.539, 3.499], atol=1e-3)
    np.testing.assert_allclose([c.nis.lower[0], c.nis.upper[0]], [2.539, 3.499], atol=1e-3)
    assert c.nees.mean.shape == (c.nis.mean.shape[0] + 1,)  # NEES from the first estimate, NIS from the first update
    for stat in (c.nees, c.nis):
        assert stat.fraction_inside >= 0.90
        assert stat.pooled_inside_effective
    # the innovations of a consistent filter are white, so the NIS meets even the bound that takes the steps
    # as independent; the NEES, correlated over many steps, need not (EKF, circle, 5 s, seed 1: 2.968 against
    # [2.979, 3.022]), and its bound that allows for the correlation is more than twice as wide
    assert c.nis.pooled_inside
    assert abs(c.nis.pooled_upper_effective - c.nis.pooled_upper) < 0.003
    assert c.nees.pooled_upper_effective - 3.0 > 2 * (c.nees.pooled_upper - 3.0)


@pytest.mark.parametrize(
    ("overrides", "nees_side", "nis_side"),
    [
        ({"filter.R": 4e-4}, "low", "low"),  # the filter trusts the sensor too little (NEES 1.75, NIS 0.80)
        ({"filter.R": 2.5e-5}, "high", "high"),  # ... too much (NEES 7.9, NIS 11.1)
        ({"filter.Q": 1e-4}, "low", "low"),  # claims far more process noise than there is (NEES 2.2, NIS 1.7)
    ],
)
def test_a_mismatched_filter_fails_the_test(overrides, nees_side, nis_side):
    c = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 3.0, **overrides}), runs=100, seed=1).consistency()
    for stat, side in ((c.nees, nees_side), (c.nis, nis_side)):
        assert stat.fraction_inside < 0.5 and not stat.pooled_inside_effective
        assert (stat.pooled > stat.pooled_upper) if side == "high" else (stat.pooled < stat.pooled_lower)


def test_the_nis_is_the_one_the_gate_judged():
    """With the chi-square gate on, exactly the measurements whose NIS (from the stored prior) exceeds the
    gate's quantile were rejected: our innovation is the update's."""
    sc = biotrack.load_scenario("circle-noise", {"T": 3.0, "filter.gate_probability": 0.99,
                                                 "faults.outlier_probability": 0.05, "faults.outlier_size": 0.05})
    r = biotrack.simulate(sc, runs=5, seed=2)
    filt = sc.filter.build(sc.noise)
    rejected_by_nis = np.zeros((5, sc.steps), dtype=bool)
    for k in range(sc.steps):
        prior = filt.predict(r.estimate[:, k], r.covariance[:, k], np.stack([r.v[:, k], r.w[:, k]], axis=1), sc.dt)
        y, S = filt.innovation(*prior, r.measurement[:, k + 1])
        rejected_by_nis[:, k] = np.einsum("ri,ri->r", y, np.linalg.solve(S, y[..., None])[..., 0]) > chi2.ppf(0.99, 3)
    rejected = (r.measurement_status[:, 1:] & StepStatus.REJECTED) != 0
    assert rejected.sum() > 10 and np.array_equal(rejected, rejected_by_nis)


def test_the_innovation_matches_filterpys_and_leaves_out_nothing_but_nan():
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0})
    r = biotrack.simulate(sc, seed=4)
    filt = sc.filter.build(sc.noise)
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731

    def residual(a, b):
        d = a - b
        d[2] = wrap(d[2])
        return d

    def mean(sigmas, W):
        m = W @ sigmas
        m[2] = wrap(sigmas[0, 2] + W @ wrap(sigmas[:, 2] - sigmas[0, 2]))
        return m

    def fx(x, dt, u):
        return np.array([x[0] + u[0] * dt * np.cos(x[2]), x[1] + u[0] * dt * np.sin(x[2]), wrap(x[2] + u[1] * dt)])

    ukf = FPUKF(dim_x=3, dim_z=3, dt=sc.dt, hx=lambda x: x.copy(), fx=fx, points=JulierSigmaPoints(3, kappa=1.0),
                x_mean_fn=mean, z_mean_fn=mean, residual_x=residual, residual_z=residual)
    ukf.Q, ukf.R = sc.noise.Q_matrix, sc.noise.R_matrix
    for k in range(0, sc.steps, 20):
        ukf.x, ukf.P = r.estimate[0, k].copy(), r.covariance[0, k].copy()
        ukf.predict(u=(r.v[0, k], r.w[0, k]))
        ukf.update(r.measurement[0, k + 1])
        prior = filt.predict(r.estimate[:1, k], r.covariance[:1, k], np.array([[r.v[0, k], r.w[0, k]]]), sc.dt)
        y, S = filt.innovation(*prior, r.measurement[:1, k + 1])
        np.testing.assert_allclose(y[0], ukf.y, atol=1e-12)
        np.testing.assert_allclose(S[0], ukf.S, rtol=1e-10, atol=1e-16)
        z = r.measurement[:1, k + 1].copy()
        z[0, 1] = np.nan
        y_nan, S_nan = filt.innovation(*prior, z)
        assert np.isnan(y_nan[0, 1]) and np.array_equal(y_nan[0, [0, 2]], y[0, [0, 2]]) and np.array_equal(S_nan, S)


def test_the_cli_json_has_a_consistency_section():
    out = subprocess.run([sys.executable, "-m", "biotrack", "run", "line-noise", "--runs", "4", "--json", "--set", "T=0.5"],
                         capture_output=True, text=True, check=True).stdout
    c = json.loads(out)["consistency"]
    assert c["runs"] == 4 and c["probability"] == 0.95
    for name in ("nees", "nis"):
        assert set(c[name]) >= {"fraction_inside", "pooled", "pooled_bound", "pooled_inside", "per_step", "interval",
                                "effective_dof", "pooled_bound_effective", "pooled_inside_effective"}
        np.testing.assert_allclose(c[name]["interval"], np.array(chi2.ppf([0.025, 0.975], 12)) / 4)
    assert len(c["nees"]["per_step"]) == 51 and len(c["nis"]["per_step"]) == 50
    out = subprocess.run([sys.executable, "-m", "biotrack", "run", "line-4", "--json", "--set", "T=0.5"],
                         capture_output=True, text=True, check=True).stdout
    assert json.loads(out)["consistency"] is None  # no filter, nothing to test


def test_consistency_needs_a_filter():
    with pytest.raises(ValueError, match="consistency needs a filter"):
        biotrack.simulate("line-4").consistency()


def test_the_consistency_is_that_of_the_filter_that_ran():
    """The scenario's UKF replaced by an EKF given to simulate: the NIS is the EKF's, as the scenario with
    filter.type ekf gives it, not the scenario's UKF replayed over the EKF's estimates."""
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0})
    as_ekf = biotrack.load_scenario("circle-noise", {"T": 2.0, "filter.type": "ekf"})
    given = biotrack.simulate(sc, runs=20, seed=5, filter=as_ekf.build_filter())
    own = biotrack.simulate(as_ekf, runs=20, seed=5)
    assert given.components == {"controller": {"class": "Bioinspired", "source": "scenario"},
                                "filter": {"class": "ExtendedKalmanFilter", "source": "given"},
                                "plant": {"class": "KinematicPlant", "source": "scenario"}}
    assert own.components["filter"] == {"class": "ExtendedKalmanFilter", "source": "scenario"}
    assert np.array_equal(given.estimate, own.estimate) and np.array_equal(given.covariance, own.covariance)
    c, c_own = given.consistency(), own.consistency()
    assert np.array_equal(c.nis.mean, c_own.nis.mean) and c.nis.pooled == c_own.nis.pooled and c.nees.pooled == c_own.nees.pooled
    replayed_ukf = dataclasses.replace(given, filter=sc.build_filter()).consistency()  # what consistency() did before it kept the filter
    assert replayed_ukf.nis.pooled != c.nis.pooled


def test_a_given_filter_without_a_filter_or_state_to_replay_is_named():
    sc = biotrack.load_scenario("line-noise", {"T": 0.5})
    none = biotrack.load_scenario("line-noise", {"T": 0.5, "filter.type": "none"}).build_filter()
    with pytest.raises(ValueError, match="consistency needs a filter \\(the filter given to simulate is NoFilter\\)"):
        biotrack.simulate(sc, filter=none).consistency()


def test_the_chi_square_quantiles_are_scipy_stats_own():
    """``chi2_quantile`` (no scipy.stats import at start-up) gives chi2.ppf's numbers, bit for bit."""
    from biotrack.analysis.consistency import chi2_quantile

    rng = np.random.default_rng(3)
    q = np.concatenate([rng.uniform(0, 1, 500), [1e-12, 0.025, 0.5, 0.95, 0.975, 0.99, 1 - 1e-12]])
    dof = np.concatenate([rng.integers(1, 10**6, 250), rng.uniform(0.01, 50, 257)])
    assert np.array_equal(chi2_quantile(q, dof), chi2.ppf(q, dof))
    assert np.isnan(chi2_quantile(0.5, 0)) and np.isnan(chi2_quantile(0.5, -1.0))
