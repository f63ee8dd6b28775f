"""The particle filter: seeded per run (batch = single to the bit), the KF's posterior mean as the
particles grow on a linear-Gaussian model, better than the KF under heavy-tailed noise."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.estimation import FilterState, KalmanFilter, ParticleFilter, StepStatus, linear_model, systematic_resample

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.5 * DT**2], [DT]])
Q = np.diag([1e-3, 1e-3])
SCALE = np.diag([0.01, 0.01])  # the measurement noise's covariance (Gaussian) or scale matrix (Student-t)
MODEL = linear_model(A, B, np.eye(2))


def _linear_run(seed, steps, dof=None):
    """Truth and measurements; with ``dof`` the measurement noise is Student-t of that scale matrix."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(steps, 1))
    x, xs, zs = np.zeros(2), [], []
    for k in range(steps):
        x = A @ x + B @ u[k] + rng.multivariate_normal(np.zeros(2), Q)
        noise = rng.multivariate_normal(np.zeros(2), SCALE)
        if dof is not None:
            noise /= np.sqrt(rng.chisquare(dof) / dof)
        xs.append(x)
        zs.append(x + noise)
    return u, np.array(xs), np.array(zs)


def _filtered(filt, u, zs, seed=0):
    state = filt.start(np.zeros((1, 2)), 0.01 * np.eye(2)[None], seed=seed)
    xs, Ps = [], []
    for k in range(len(u)):
        state = filt.update_state(filt.predict_state(state, u[k][None], DT), zs[k][None])
        xs.append(state.x[0])
        Ps.append(state.P[0])
    return np.array(xs), np.array(Ps)


def test_a_batch_equals_its_runs_one_at_a_time_to_the_bit():
    sc = biotrack.load_scenario("circle-noise", {"filter.type": "particle", "filter.particles": 64, "T": 0.5})
    batch = biotrack.simulate(sc, runs=4, seed=9)
    for i in range(4):
        single = biotrack.simulate(sc, runs=[i], seed=9)
        for f in ("estimate", "covariance", "v", "w", "true_pose", "measurement_status"):
            assert np.array_equal(getattr(batch, f)[i], getattr(single, f)[0]), f
    # the runs do differ: each has its own particles
    assert not np.array_equal(batch.estimate[0], batch.estimate[1])


def test_a_state_steps_to_the_same_next_state_and_is_left_untouched():
    filt = ParticleFilter(model=MODEL, Q=Q, R=SCALE, particles=50)
    state = filt.start(np.zeros((2, 2)), 0.01 * np.tile(np.eye(2), (2, 1, 1)), seed=3, runs=[5, 8])
    copies = [a.copy() for a in state.extra]
    u, z = np.ones((2, 1)), np.full((2, 2), 0.05)
    a = filt.update_state(filt.predict_state(state, u, DT), z)
    b = filt.update_state(filt.predict_state(state, u, DT), z)
    assert all(np.array_equal(p, q) for p, q in zip(a.extra, b.extra)) and np.array_equal(a.x, b.x)
    assert all(np.array_equal(p, q) for p, q in zip(state.extra, copies))
    # run 8 of that batch is run 8 alone
    alone = filt.start(np.zeros((1, 2)), 0.01 * np.eye(2)[None], seed=3, runs=[8])
    alone = filt.update_state(filt.predict_state(alone, u[:1], DT), z[:1])
    assert np.array_equal(alone.x[0], a.x[1]) and np.array_equal(alone.extra[0][0], a.extra[0][1])


def test_the_mean_approaches_the_kalman_filter_as_the_particles_grow():
    """On a linear-Gaussian model the KF's mean is the exact posterior mean; the particle filter's Monte
    Carlo error falls as 1/sqrt(N): measured in KF posterior standard deviations (fixed seeds)."""
    u, _, zs = _linear_run(1, 200)
    kf, kP = _filtered(KalmanFilter(model=MODEL, Q=Q, R=SCALE), u, zs)
    sd = np.sqrt(np.diagonal(kP, axis1=1, axis2=2))

    def gap(n):
        pf, _ = _filtered(ParticleFilter(model=MODEL, Q=Q, R=SCALE, particles=n), u, zs, seed=3)
        return float(np.sqrt(np.mean(((pf - kf) / sd) ** 2)))

    small, large = gap(100), gap(1600)
    assert large < 0.1
    assert large < small / 2.5  # sqrt(16) = 4 in theory


def test_it_beats_the_kalman_filter_under_heavy_tailed_measurement_noise():
    """Student-t noise with 2.5 degrees of freedom: the KF with the true covariance (5 times the scale)
    is the best linear filter; the particle filter with the Student-t likelihood is 15% better or more."""
    dof = 2.5
    u, truth, zs = _linear_run(2, 1000, dof=dof)
    kf, _ = _filtered(KalmanFilter(model=MODEL, Q=Q, R=SCALE * dof / (dof - 2)), u, zs)
    pf, _ = _filtered(ParticleFilter(model=MODEL, Q=Q, R=SCALE, particles=300, likelihood="student_t", dof=dof), u, zs, seed=3)
    rmse_kf, rmse_pf = (float(np.sqrt(np.mean((e - truth) ** 2))) for e in (kf, pf))
    assert rmse_pf < 0.85 * rmse_kf


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40), st.floats(0.0, 0.999999))
def test_systematic_resampling_keeps_each_particle_floor_or_ceil_of_n_w_times(raw, u0):
    w = np.array(raw) + 1e-3
    w /= w.sum()
    idx = systematic_resample(w, u0)
    assert np.all(np.diff(idx) >= 0) and idx.min() >= 0 and idx.max() < w.size
    counts = np.bincount(idx, minlength=w.size)
    assert counts.sum() == w.size
    assert np.all(counts >= np.floor(w.size * w - 1e-9)) and np.all(counts <= np.ceil(w.size * w + 1e-9))


def test_a_missing_measurement_leaves_the_weights_alone():
    filt = ParticleFilter(model=MODEL, Q=Q, R=SCALE, particles=50)
    state = filt.predict_state(filt.start(np.zeros((1, 2)), 0.01 * np.eye(2)[None], seed=1), np.ones((1, 1)), DT)
    after = filt.update_state(state, np.full((1, 2), np.nan))
    assert after.status[0] == StepStatus.MISSING
    assert np.array_equal(after.extra[1], state.extra[1]) and np.allclose(after.x, state.x, atol=1e-15)
    partial = filt.update_state(state, np.array([[0.1, np.nan]]))
    assert partial.status[0] == StepStatus.PARTIAL and np.all(np.isfinite(partial.x))


def test_the_particle_filter_refuses_bad_parameters():
    with pytest.raises(ValueError, match=r"filter\.particles must be an integer >= 2"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE, particles=1)
    with pytest.raises(ValueError, match=r"filter\.Q must be positive definite for the particle filter"):
        ParticleFilter(model=MODEL, Q=0.0, R=SCALE)
    with pytest.raises(ValueError, match=r"filter\.resample_threshold must be in \(0, 1\]"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE, resample_threshold=0.0)
    with pytest.raises(ValueError, match=r"filter\.likelihood must be one of gaussian, student_t"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE, likelihood="cauchy")
    with pytest.raises(ValueError, match=r"filter\.gate_probability: the particle filter has no gate"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE, gate_probability=0.99)
    with pytest.raises(TypeError, match="start / predict_state / update_state"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE).update(np.zeros((1, 2)), np.eye(2)[None], np.zeros((1, 2)))
    with pytest.raises(ValueError, match="runs must name one index per run"):
        ParticleFilter(model=MODEL, Q=Q, R=SCALE).start(np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1)), runs=[0])
    assert isinstance(FilterState(np.zeros((1, 2)), np.eye(2)[None]).status, np.ndarray)
