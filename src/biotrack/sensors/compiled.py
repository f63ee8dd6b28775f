"""A sensor's reading of one robot, in compiled code: the sample's unit errors drawn from the robot's own
stream, made Gauss-Markov and heavy-tailed, scaled by the square root of R and added to h (each kind's
own, ``pose``, ``position``, ``landmarks``), NaN where a part is not seen.

``sample`` is the one copy of a reading with its faults (``sensors.faults``), around ``read``: the
compiled cycle calls it for each lane at the steps a sample is due, and ``sensors.Readings`` (the object
path) for each run. A run's errors come from PCG64(SeedSequence(seed, spawn_key=(run, STREAM))) in
numpy's order: the sample's parts x m standard normals, then, with tails, one chi-square per part; its
faults from their own stream (``faults.fault_streams``), one draw of each kind a sample.
"""

import math

import numpy as np

from .._jit import jit, jit_inline, jit_piece
from ..geometry import wrap_scalar
from ..noise.pcg64 import chisquare, standard_normal
from . import faults, landmarks, position
from . import pose as pose_sensor

POSE, POSITION, LANDMARKS = pose_sensor.KIND, position.KIND, landmarks.KIND
M, PARTS, L, DOF, SLOPE, RANGE, HALF_FOV = 0, 1, 2, 8, 9, 10, 11
"""Slots of a sensor's parameter vector: the reading's size m, the parts of a sample, the lower Cholesky
factor of R (l00, l10, l11, l20, l21, l22; m x m used), the Student-t degrees of freedom (0: Gaussian),
the range's slope (landmarks), the range and half the field of view a landmark is seen within."""
SIZE = 12


def params(config, R, dof):
    """The parameter vector of a ``SensorConfig`` with the covariance R of one reading (m x m)."""
    k = config.kind
    C = np.zeros((3, 3))
    m = k.SIZE
    C[:m, :m] = np.linalg.cholesky(np.asarray(R, dtype=float))
    p = np.zeros(SIZE)
    p[M], p[PARTS] = m, len(config.parts())
    p[L:L + 6] = C[0, 0], C[1, 0], C[1, 1], C[2, 0], C[2, 1], C[2, 2]
    p[DOF], p[SLOPE] = dof, config.range_std_slope
    p[RANGE], p[HALF_FOV] = (landmarks.max_range(config), 0.5 * config.field_of_view) if k is landmarks else (math.inf, math.pi)
    return p


def marks(config):
    """The landmarks (parts, 2) as ``read`` takes them (an empty map for the other kinds)."""
    return np.ascontiguousarray(np.asarray(config.landmarks if config.landmarks else np.zeros((0, 2)), dtype=float).reshape(-1, 2))


@jit_inline
def _clean(kind, S, marks, i, x, y, theta):
    """h of part i from the pose, padded to three components, and whether it is seen."""
    if kind == LANDMARKS:
        r, b = landmarks.range_bearing(x, y, theta, marks[i, 0], marks[i, 1])
        return (r, b, 0.0), landmarks.visible(r, b, S[RANGE], S[HALF_FOV])
    if kind == POSITION:
        return (x, y, 0.0), True
    return (x, y, theta), True


@jit_piece
def read(kind, S, marks, pose, a, gen, e, out, j):
    """Robot j's sample from its true pose: its unit errors drawn from ``gen`` (returned advanced) into
    column j of ``e`` (parts * m, robots), Gauss-Markov with the coefficient ``a`` (0: white, as every
    sample of a white sensor and the first of any), and its readings into column j of ``out`` (parts * m,
    robots), part i in rows i m .. i m + m - 1, NaN where the part is not seen."""
    m, parts = int(S[M]), int(S[PARTS])
    for q in range(parts * m):  # the white draws first, in numpy's order, parked in ``out``
        out[q, j], gen = standard_normal(gen)
    if S[DOF] > 0.0:
        for i in range(parts):
            c, gen = chisquare(gen, S[DOF])
            s = math.sqrt((S[DOF] - 2.0) / c)
            for q in range(i * m, i * m + m):
                out[q, j] *= s
    b = math.sqrt(1.0 - a * a)
    for q in range(parts * m):  # e_j = a e_{j-1} + sqrt(1 - a^2) w_j
        e[q, j] = a * e[q, j] + b * out[q, j]
    for i in range(parts):
        (c0, c1, c2), seen = _clean(kind, S, marks, i, pose[0], pose[1], pose[2])
        q = i * m
        u0, u1 = e[q, j], e[q + 1, j]
        n0 = S[L] * u0
        n1 = S[L + 1] * u0 + S[L + 2] * u1
        if kind == LANDMARKS:
            n0 += S[SLOPE] * c0 * u0
            out[q, j], out[q + 1, j] = c0 + n0, wrap_scalar(c1 + n1)
        else:
            out[q, j], out[q + 1, j] = c0 + n0, c1 + n1
        if kind == POSE:
            u2 = e[q + 2, j]
            out[q + 2, j] = wrap_scalar(c2 + S[L + 3] * u0 + S[L + 4] * u1 + S[L + 5] * u2)
        if not seen:
            for c in range(m):
                out[q + c, j] = np.nan
    return gen


@jit_piece
def sample(kind, S, marks, Q, pose, t, a, gen, fault_gens, e, out, held, j):
    """``read`` with the faults Q (``sensors.faults`` slots) of a sample taken at time t (-inf: the first,
    which starts the filter: its fault draws are made and it is left alone). The bias and outlier offset
    the pose the sensor reads from; a stuck sensor repeats column j of ``held`` (parts * m, robots: the
    last sample before ``stuck_from``, kept here); a dropped sample is NaN. Returns (gen, fault_gens,
    fault flags)."""
    flags, dropped = 0, False
    active = Q[faults.ACTIVE] != 0.0
    if active:
        o, flags, dropped, fault_gens = faults.draw(Q, t, fault_gens)
        if t == -math.inf:
            flags, dropped = 0, False
        else:
            pose = (pose[0] + o[0], pose[1] + o[1], wrap_scalar(pose[2] + o[2]))
    gen = read(kind, S, marks, pose, a, gen, e, out, j)
    if active:
        rows = int(S[M] * S[PARTS])
        if faults.stuck(Q, t):
            for q in range(rows):
                out[q, j] = held[q, j]
            flags |= faults.STUCK
        if dropped:
            for q in range(rows):
                out[q, j] = np.nan
            flags |= faults.DROPOUT
        if t < Q[faults.STUCK_FROM]:
            for q in range(rows):
                held[q, j] = out[q, j]
    return gen, fault_gens, flags


@jit
def sample_all(kind, S, marks, Q, poses, t, a, gens, fault_gens, e, out, held, flags):
    """``sample`` for every run: poses (runs, 3), generators (runs, 4) and fault generators (runs, 3, 4)
    advanced in place, errors, readings and held samples (parts * m, runs), the fault flags into flags (runs,)."""
    for j in range(poses.shape[0]):
        g, fg, flags[j] = sample(kind, S, marks, Q, (poses[j, 0], poses[j, 1], poses[j, 2]), t, a, (gens[j, 0], gens[j, 1], gens[j, 2], gens[j, 3]),
                                 faults.take_fault_gens(fault_gens, j), e, out, held, j)
        gens[j, 0], gens[j, 1], gens[j, 2], gens[j, 3] = g
        faults.put_fault_gens(fault_gens, j, fg)
