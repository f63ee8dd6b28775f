"""The particle filter (sequential importance resampling), a reference for non-Gaussian noise.

Each run carries N particles and their weights. Predict moves every particle through the model and adds
process noise drawn from N(0, Q); update multiplies each weight by the measurement likelihood of its
particle (Gaussian with covariance R, or a multivariate Student-t of ``dof`` degrees of freedom and
scale R, for heavy-tailed sensors), reports the weighted mean (on the circle for angles) and
covariance, and resamples systematically (one uniform draw, N evenly spaced positions) when the
effective sample size 1 / sum(w^2) falls below ``resample_threshold`` N (Gordon et al. 1993; Doucet &
Johansen 2009).

Random numbers come from ``noise.filter_generator(seed, run, step)``: run i draws the same alone as in
any batch, and a state gives the same next state however often it is stepped.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import types

from .._jit import MEASUREMENT_FN, PROCESS_FN, jit, kernel, mask, mat, mats, vec
from ..checks import check_number
from ..geometry import residual, wrap_scalar
from ..noise.streams import covariance_sqrt, filter_generator
from .base import Filter, flags
from .health import MISSING, check_bad_covariance, covariance_health, finite_components, measurement_status, take_block, take_rows
from .state import FilterState, run_ids
from .ukf import unscented_transform

LIKELIHOODS = ("gaussian", "student_t")


@jit
def scatter(centres, L, draws, angles):
    """Rows centres_j + L draws_j, angle components wrapped: samples of N(centres_j, L L^T)."""
    out = centres.copy()
    n = out.shape[1]
    for j in range(out.shape[0]):
        for a in range(n):
            for b in range(n):
                out[j, a] += L[a, b] * draws[j, b]
            if angles[a]:
                out[j, a] = wrap_scalar(out[j, a])
    return out


@jit
def particle_predict(particles, u, dt, model_f, params, LQ, draws, angles):
    """x_j = f(x_j, u) + L_Q draws_j for every particle."""
    moved = np.empty_like(particles)
    for j in range(particles.shape[0]):
        moved[j] = model_f(particles[j], u, dt, params)
    return scatter(moved, LQ, draws, angles)


@jit
def systematic_resample(w, u0):
    """Indices of the particles kept: N positions (u0 + j) / N, u0 in [0, 1), against the weights' CDF."""
    n = w.size
    idx = np.empty(n, dtype=np.int64)
    i = 0
    c = w[0]
    for j in range(n):
        pos = (u0 + j) / n
        while pos > c and i < n - 1:
            i += 1
            c += w[i]
        idx[j] = i
    return idx


@jit
def particle_moments(particles, w, angles):
    """Weighted mean (on the circle for angles) and covariance of the particles, and REPAIRED or 0."""
    n = particles.shape[1]
    x, P = unscented_transform(particles, w, w, np.zeros((n, n)), angles)
    P, repaired = covariance_health(P)
    return x, P, repaired


@jit
def particle_update(particles, w, z, u0, model_h, params, R, student, dof, threshold, x_angles, z_angles):
    """Reweight by the likelihood of the finite components of z, estimate, resample when the ESS is low;
    returns (particles, w, x, P, status)."""
    n = w.size
    ok = finite_components(z)
    if ok.size == 0:
        x, P, repaired = particle_moments(particles, w, x_angles)
        return particles.copy(), w.copy(), x, P, MISSING | repaired
    whole = ok.size == z.size
    angles = take_rows(z_angles, ok)
    z_ok = take_rows(z, ok)
    R_inv = np.linalg.inv(take_block(R, ok))
    logw = np.log(w)
    for j in range(n):
        z_j = model_h(particles[j], params)
        y = residual(z_ok, z_j if whole else take_rows(z_j, ok), angles)
        d2 = 0.0
        for a in range(ok.size):
            for b in range(ok.size):
                d2 += y[a] * R_inv[a, b] * y[b]
        logw[j] += -0.5 * (dof + ok.size) * math.log1p(d2 / dof) if student else -0.5 * d2
    w_new = np.exp(logw - logw.max())
    w_new /= w_new.sum()
    x, P, repaired = particle_moments(particles, w_new, x_angles)
    if 1.0 / np.sum(w_new**2) < threshold * n:
        particles = particles[systematic_resample(w_new, u0)]
        w_new = np.full(n, 1.0 / n)
    else:
        particles = particles.copy()
    return particles, w_new, x, P, measurement_status(ok.size, z.size) | repaired


@kernel(types.Tuple((mats, mat, mats, flags))(mats, mat, types.float64, PROCESS_FN, vec, mat, mats, mat, mask))
def _particle_predict_batch(particles, u, dt, f, params, LQ, draws, weights, angles):
    runs, _, n = particles.shape
    out, x, P = np.empty_like(particles), np.empty((runs, n)), np.empty((runs, n, n))
    status = np.empty(runs, dtype=np.int8)
    for i in range(runs):
        out[i] = particle_predict(particles[i], u[i], dt, f, params, LQ, draws[i], angles)
        x[i], P[i], status[i] = particle_moments(out[i], weights[i], angles)
    return out, x, P, status


@kernel(
    types.Tuple((mats, mat, mat, mats, flags))(
        mats, mat, mat, vec, MEASUREMENT_FN, vec, mat, types.boolean, types.float64, types.float64, mask, mask
    )
)
def _particle_update_batch(particles, w, z, u0, h, params, R, student, dof, threshold, x_angles, z_angles):
    runs, _, n = particles.shape
    p_new, w_new = np.empty_like(particles), np.empty_like(w)
    x, P = np.empty((runs, n)), np.empty((runs, n, n))
    status = np.empty(runs, dtype=np.int8)
    for i in range(runs):
        p_new[i], w_new[i], x[i], P[i], status[i] = particle_update(
            particles[i], w[i], z[i], u0[i], h, params, R, student, dof, threshold, x_angles, z_angles
        )
    return p_new, w_new, x, P, status


def check_settings(particles, resample_threshold, likelihood, dof):
    """The rules of the particle filter's own keys (the scenario's loader checks them whichever filter runs)."""
    if isinstance(particles, bool) or not isinstance(particles, (int, np.integer)) or particles < 2:
        raise ValueError(f"filter.particles must be an integer >= 2, got {particles!r}")
    if not (np.isfinite(resample_threshold) and 0 < resample_threshold <= 1):
        raise ValueError(f"filter.resample_threshold must be in (0, 1] (a fraction of the particles), got {resample_threshold!r}")
    if likelihood not in LIKELIHOODS:
        raise ValueError(f"filter.likelihood must be one of {', '.join(LIKELIHOODS)}, got {likelihood!r}")
    check_number("filter.dof", dof, above=0)


@dataclass(frozen=True)
class ParticleFilter(Filter):
    """SIR with ``particles`` per run, resampling below ``resample_threshold`` N effective particles,
    and a ``likelihood`` "gaussian" (covariance R) or "student_t" (scale R, ``dof`` > 0).

    Q must be positive definite (the particles' process noise). The state carries, per run, the
    particles (``extra[0]``, (runs, N, n)), their weights (``extra[1]``), the uniform draw of the next
    resampling, the step count, the run index and the seed.
    """

    replayable = False
    particles: int = 500
    resample_threshold: float = 0.5
    likelihood: str = "gaussian"
    dof: float = 4.0

    def __post_init__(self):
        super().__post_init__()
        check_settings(self.particles, self.resample_threshold, self.likelihood, self.dof)
        if np.linalg.eigvalsh(self.Q).min() <= 0:
            raise ValueError("filter.Q must be positive definite for the particle filter (its particles' process noise)")
        if self.gate_probability is not None:
            raise ValueError("filter.gate_probability: the particle filter has no gate; weigh outliers with likelihood = 'student_t'")
        object.__setattr__(self, "_LQ", np.ascontiguousarray(covariance_sqrt(self.Q)))

    def _draws(self, ids, seeds, step):
        """Each run's standard normals (N, n) and one uniform for the step."""
        shape = (self.particles, self.model.n)
        normals, uniforms = np.empty((ids.size, *shape)), np.empty(ids.size)
        for i in range(ids.size):
            g = filter_generator(int(seeds[i]), int(ids[i]), int(step[i]))
            normals[i], uniforms[i] = g.standard_normal(shape), g.random()
        return normals, uniforms

    def start(self, x0, P0, seed=0, runs=None):
        """Particles drawn from N(x0, P0) per run, equally weighted."""
        x, P = self._inputs(x0, P0)
        ids = run_ids(runs, x.shape[0])
        seeds = np.full(ids.size, int(seed), dtype=object)  # Python ints: seeds of any size, as SeedSequence takes
        step = np.zeros(ids.size, dtype=np.int64)
        normals, uniforms = self._draws(ids, seeds, step)
        angles = self.model.state_angles
        particles = np.stack(
            [scatter(np.repeat(x[i : i + 1], self.particles, axis=0), np.ascontiguousarray(covariance_sqrt(P[i])), normals[i], angles) for i in range(ids.size)]
        )
        weights = np.full((ids.size, self.particles), 1.0 / self.particles)
        return FilterState(x.copy(), P.copy(), (particles, weights, uniforms, step, ids, seeds))

    def predict_state(self, state, u, dt):
        m = self.model
        _, _, u = self._inputs(state.x, state.P, u=u)
        particles, weights, _, step, ids, seeds = state.extra
        step = step + 1
        normals, uniforms = self._draws(ids, seeds, step)
        moved, x, P, status = _particle_predict_batch(
            np.ascontiguousarray(particles), u, float(dt), m.f, m.params, self._LQ, normals, np.ascontiguousarray(weights), m.state_angles
        )
        check_bad_covariance(status, self.on_bad_covariance, "filter predict")
        return FilterState(x, P, (moved, weights, uniforms, step, ids, seeds), status)

    def update_state(self, state, z):
        m = self.model
        _, _, z = self._inputs(state.x, state.P, z=z)
        particles, weights, uniforms, step, ids, seeds = state.extra
        particles, weights, x, P, status = _particle_update_batch(
            np.ascontiguousarray(particles), np.ascontiguousarray(weights), z, np.ascontiguousarray(uniforms),
            m.h, m.params, self.R, self.likelihood == "student_t", float(self.dof), float(self.resample_threshold),
            m.state_angles, m.meas_angles,
        )
        check_bad_covariance(status, self.on_bad_covariance, "filter update")
        return FilterState(x, P, (particles, weights, uniforms, step, ids, seeds), status)

    def predict_with_status(self, x, P, u, dt):
        raise TypeError(_STATEFUL)

    def update_with_status(self, x, P, z):
        raise TypeError(_STATEFUL)


_STATEFUL = "the particle filter carries its particles beyond (x, P): use start / predict_state / update_state"
