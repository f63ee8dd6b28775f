"""The adaptive UKF: the UKF when the adaptation is off, Q and R estimates that converge to the true ones
on a long seeded run, and estimates that stay symmetric PSD."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.estimation import AdaptiveUKF, KalmanFilter, linear_model, nearest_psd, unicycle_pose_model
from biotrack.geometry import wrap_angle

FIELDS = ("estimate", "covariance", "v", "w")


@pytest.mark.parametrize("name", ["circle-noise", "high-noise"])
def test_with_the_adaptation_off_it_is_the_ukf(name):
    sc = biotrack.load_scenario(name, {"T": 3.0})
    ukf = biotrack.simulate(sc, runs=3, seed=4)
    off = biotrack.simulate(sc.with_overrides({"filter.type": "adaptive_ukf", "filter.adapt": "none"}), runs=3, seed=4)
    for f in FIELDS:
        np.testing.assert_allclose(getattr(off, f), getattr(ukf, f), rtol=0, atol=1e-12, err_msg=f)


def _kf_and_adaptive_off():
    """The Kalman filter and the adaptive UKF with its adaptation off, on one linear model."""
    model = linear_model(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]]), np.eye(2))
    Q, R = np.diag([1e-3, 2e-3]), np.diag([0.05, 0.08])
    return KalmanFilter(model=model, Q=Q, R=R), AdaptiveUKF(model=model, Q=Q, R=R, adapt="none")


def test_with_the_adaptation_off_it_is_the_kf_on_a_linear_model(rng):
    kf, off = _kf_and_adaptive_off()
    a = kf.start(np.zeros((1, 2)), np.eye(2)[None])
    b = off.start(np.zeros((1, 2)), np.eye(2)[None])
    for _ in range(200):
        u, z = rng.normal(size=(1, 1)), rng.normal(size=(1, 2))
        a = kf.update_state(kf.predict_state(a, u, 0.1), z)
        b = off.update_state(off.predict_state(b, u, 0.1), z)
        np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-12)


def _open_loop_estimates(filt, Q_true, R_true, runs, steps, seed):
    """Drive the Euler unicycle (2.50) round a circle with noise Q_true, R_true, a batch of runs; the
    filter's Q_k and R_k, shape (runs, steps, 3, 3)."""
    rng = np.random.default_rng(seed)
    dt, v, w = 0.01, 1.0, 0.5
    process = rng.standard_normal((runs, steps, 3)) @ np.linalg.cholesky(Q_true).T
    sensor = rng.standard_normal((runs, steps, 3)) @ np.linalg.cholesky(R_true).T
    theta = np.concatenate([np.zeros((runs, 1)), np.cumsum(w * dt + process[..., 2], axis=1)], axis=1)
    step = np.stack([v * dt * np.cos(theta[:, :-1]), v * dt * np.sin(theta[:, :-1])], axis=-1)
    z = np.concatenate([np.cumsum(step + process[..., :2], axis=1), wrap_angle(theta[:, 1:])[..., None]], axis=-1) + sensor
    u = np.tile([v, w], (runs, 1))
    state = filt.start(np.zeros((runs, 3)), np.tile(R_true, (runs, 1, 1)))
    Qs, Rs = np.empty((runs, steps, 3, 3)), np.empty((runs, steps, 3, 3))
    for k in range(steps):
        state = filt.update_state(filt.predict_state(state, u, dt), z[:, k])
        Qs[:, k], Rs[:, k] = state.extra
    return Qs, Rs


def _assert_symmetric_psd(Ms, floor=0.0):
    assert np.array_equal(Ms, np.swapaxes(Ms, -1, -2))
    assert np.linalg.eigvalsh(Ms).min() >= floor - 1e-15


Q_TRUE = np.diag([1e-4, 2e-4, 5e-5])
R_TRUE = np.diag([1e-4, 3e-4, 2e-4])


def test_what_it_does_not_adapt_is_its_own_at_every_step(rng):
    """A copy with another R (a replay gives each landmark reading the R of its range) fuses with that R, and a
    copy with another Q predicts with that Q, where they are not adapted: the starting R was used for every
    reading, and a replay fused a camera of centimetres as if it had millimetres."""
    import dataclasses

    kf, off = _kf_and_adaptive_off()
    Q, R = kf.Q, kf.R
    a = kf.start(np.zeros((1, 2)), np.eye(2)[None])
    b = off.start(np.zeros((1, 2)), np.eye(2)[None])
    for k in range(50):
        scale = 1.0 + k  # each step its own Q and R
        u, z = rng.normal(size=(1, 1)), rng.normal(size=(1, 2))
        kf_k, off_k = (dataclasses.replace(f, Q=Q * scale, R=R * scale) for f in (kf, off))
        a = kf_k.update_state(kf_k.predict_state(a, u, 0.1), z)
        b = off_k.update_state(off_k.predict_state(b, u, 0.1), z)
        np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)


def test_the_process_noise_estimate_converges_to_the_true_q():
    """From the thesis's tuning Q = 1e-6 (50 to 200 times too small), 8 runs of 8000 steps, b = 0.997
    (a memory of about 330 steps): over the last 2000 steps Q_k averages within 10% of the true Q on each
    axis, with estimated correlations near zero."""
    filt = AdaptiveUKF(model=unicycle_pose_model(), Q=1e-6, R=R_TRUE, adapt="Q", forgetting=0.997)
    Qs, Rs = _open_loop_estimates(filt, Q_TRUE, R_TRUE, runs=8, steps=8000, seed=11)
    _assert_symmetric_psd(Qs)
    assert np.array_equal(Rs, np.broadcast_to(R_TRUE, Rs.shape))  # R is not adapted
    mean = Qs[:, 6000:].mean(axis=(0, 1))
    np.testing.assert_allclose(np.diag(mean), np.diag(Q_TRUE), rtol=0.10)
    sd = np.sqrt(np.diag(mean))
    assert np.abs(mean / np.outer(sd, sd) - np.eye(3)).max() < 0.1
    # and it did have to travel: over the first 1000 steps it is still far below
    assert np.all(np.diag(Qs[:, :1000].mean(axis=(0, 1))) < 0.5 * np.diag(Q_TRUE))


def test_the_measurement_noise_estimate_converges_to_the_true_r():
    """From R ten times too large, 8 runs of 4000 steps: over the last 2000 R_k averages within 5%."""
    filt = AdaptiveUKF(model=unicycle_pose_model(), Q=Q_TRUE, R=10 * R_TRUE, adapt="R", forgetting=0.997)
    Qs, Rs = _open_loop_estimates(filt, Q_TRUE, R_TRUE, runs=8, steps=4000, seed=12)
    _assert_symmetric_psd(Rs, floor=1e-3 * 10 * np.diag(R_TRUE).min())
    mean = Rs[:, 2000:].mean(axis=(0, 1))
    np.testing.assert_allclose(np.diag(mean), np.diag(R_TRUE), rtol=0.05)


def test_adapting_q_beats_the_mistuned_ukf_in_the_loop():
    """At Q = R = 1e-4 (Fig. 5.1), from the thesis's Q = 1e-6: the estimate is at least 1.5 times better."""
    sc = biotrack.load_scenario("high-noise", {"filter.Q": 1e-6, "T": 5.0})
    fixed = biotrack.simulate(sc, runs=8, seed=2).metrics().mean()["estimation_rmse"]
    adaptive = biotrack.simulate(sc.with_overrides({"filter.type": "adaptive_ukf"}), runs=8, seed=2).metrics().mean()
    assert adaptive["estimation_rmse"] < fixed / 1.5


@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=9, max_size=9),
    st.sampled_from([0.0, 1e-6, 1.0]),
)
def test_nearest_psd_is_symmetric_with_eigenvalues_above_the_floor(entries, floor):
    M = np.array(entries).reshape(3, 3)
    out = nearest_psd(M, floor)
    assert np.array_equal(out, out.T)
    assert np.linalg.eigvalsh(out).min() >= floor - 1e-9 * max(1.0, np.abs(M).max())
    # a matrix already above the floor comes back (to rounding)
    again = nearest_psd(out + 0.0, floor)
    np.testing.assert_allclose(again, out, atol=1e-9 * max(1.0, np.abs(M).max()))


def test_the_adaptive_ukf_refuses_bad_parameters():
    with pytest.raises(ValueError, match=r"filter\.adapt must be one of QR, Q, R, none"):
        AdaptiveUKF(Q=1e-6, R=1e-4, adapt="P")
    with pytest.raises(ValueError, match=r"filter\.forgetting must be in \(0, 1\)"):
        AdaptiveUKF(Q=1e-6, R=1e-4, forgetting=1.0)
    with pytest.raises(TypeError, match="start / predict_state / update_state"):
        AdaptiveUKF(Q=1e-6, R=1e-4).predict(np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 2)), 0.01)


def test_the_process_noise_estimate_never_falls_below_the_given_q():
    """The given Q is the least: from a Q five times the true one, innovations smaller than S (which Sage-Husa
    reads as less process noise) leave Q_k at the given Q plus a PSD excess, never below it (left free, it
    went to zero and a replayed robot was lost)."""
    given = 5 * Q_TRUE
    filt = AdaptiveUKF(model=unicycle_pose_model(), Q=given, R=R_TRUE, adapt="Q", forgetting=0.99)
    Qs, _ = _open_loop_estimates(filt, Q_TRUE, R_TRUE, runs=4, steps=2000, seed=13)
    _assert_symmetric_psd(Qs)
    assert np.linalg.eigvalsh(Qs - given).min() >= -1e-15
    assert np.abs(Qs[:, 1000:].mean(axis=(0, 1)) - given).max() < 0.2 * given.max()  # and near it: no excess to find
