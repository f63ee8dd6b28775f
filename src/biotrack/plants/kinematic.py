"""The true robot the loop drives, and the disturbances that make it differ from the filter's model.

The filter and the controller know the nominal robot: wheel radius R and track width D_w from the
scenario's ``robot`` section, the unicycle (2.50), Gaussian noise of covariances Q and R (3.13-3.14).
A scenario's ``disturbance`` section makes the plant disagree with that on purpose:

- model mismatch: the plant turns the commanded (v, w) into wheel speeds with the nominal geometry
  (2.51-2.52) and executes them with the true one, R (1 + wheel_radius_error) and
  D_w (1 + track_width_error) (2.53-2.54), so v_true = (1 + e_R) v and w_true = (1 + e_R) / (1 + e_D) w;
  ``heading_rate_bias`` (rad/s) is then added to the turn rate;
- heavy-tailed noise: ``process_dof`` / ``measurement_dof`` = nu > 2 make the process or measurement
  noise multivariate Student-t with nu degrees of freedom and the *same* covariance Q or R (the Gaussian
  draw of a step divided by sqrt(chi2_nu / (nu - 2))); 0 keeps it Gaussian;
- a kick: at ``kick_time`` the true pose jumps by ``kick`` = (forward, left, heading) in the robot's
  frame (m, m, rad), as if pushed;
- a large initial error: ``start_std`` spreads each run's start pose about ``start`` (Gaussian, standard
  deviations in m, m, rad), and ``estimate_offset`` puts the filter's first estimate off the first
  measurement by that pose offset (widen ``filter.P0`` to match).

Random draws come from each run's own streams, ``run_generator(seed, run, stream)``, one stream per
kind of draw, so run i gives the same numbers alone as in any batch, and switching one disturbance on
leaves every other draw unchanged (a mismatched run and a clean run share their noise). The draws
(the noise with its tails, the start spread) are the cycle's (``biotrack.sim.cycle``), the plant's
motion under the mismatch and the kick is ``kinematic_step``.
"""

import math
from dataclasses import dataclass

import numpy as np

from .. import vmath
from .._jit import jit_inline
from ..geometry import wrap_scalar
from ..robot import DifferentialDrive, unicycle_step
from ..specs import spec


def _check_vector(name, value, nonnegative=False):
    if len(value) != 3:
        raise ValueError(f"disturbance.{name} must be a pose offset [x, y, theta], got {list(value)!r}")
    if nonnegative and min(value) < 0:
        raise ValueError(f"disturbance.{name} holds standard deviations and must not be negative, got {list(value)!r}")


def _check_dof(name, value):
    if not (value == 0 or value > 2):
        raise ValueError(f"disturbance.{name} must be 0 (Gaussian) or a number of degrees of freedom > 2, got {value!r}")


@dataclass(frozen=True)
class Disturbance:
    """``disturbance``: how the plant differs from the filter's model (all off by default)."""

    wheel_radius_error: float = 0.0
    track_width_error: float = 0.0
    heading_rate_bias: float = 0.0
    process_dof: float = 0.0
    measurement_dof: float = 0.0
    kick_time: float = 0.0
    kick: tuple = (0.0, 0.0, 0.0)
    start_std: tuple = (0.0, 0.0, 0.0)
    estimate_offset: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("wheel_radius_error", "track_width_error"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > -1.0):
                raise ValueError(f"disturbance.{name} is a relative error and must be > -1 (a positive true size), got {value!r}")
        if not math.isfinite(self.heading_rate_bias):
            raise ValueError(f"disturbance.heading_rate_bias must be finite, got {self.heading_rate_bias!r}")
        _check_dof("process_dof", self.process_dof)
        _check_dof("measurement_dof", self.measurement_dof)
        _check_vector("kick", self.kick)
        _check_vector("start_std", self.start_std, nonnegative=True)
        _check_vector("estimate_offset", self.estimate_offset)
        if not (math.isfinite(self.kick_time) and self.kick_time >= 0):
            raise ValueError(f"disturbance.kick_time must be a time >= 0 (s), got {self.kick_time!r}")
        if any(self.kick) and self.kick_time <= 0:
            raise ValueError("disturbance.kick_time must be > 0 (s) when a kick is given")

    @property
    def is_default(self):
        return self == Disturbance()

    @property
    def noise_params(self):
        """(process_dof, measurement_dof, start_std (3), estimate_offset (3)): the disturbances of the draws."""
        return np.array([self.process_dof, self.measurement_dof, *self.start_std, *self.estimate_offset], dtype=float)


# slots of the kinematic plant's parameter vector (``KinematicPlant.spec``)
EXACT_ARC, RADIUS, TRACK, TRUE_RADIUS, TRUE_TRACK, HEADING_RATE_BIAS, KICK_STEP, KICK = 0, 1, 2, 3, 4, 5, 6, 7
SIZE = KICK + 3
"""The vector's length; the limited and dynamic plants put their own slots after it."""
KIND = 0
"""The compiled cycle's code for the kinematic plant; its state is the pose (3)."""


@jit_inline
def wheel_targets(p, v, w):
    """The wheel angular speeds (w_L, w_R) the robot's drive asks for (v, w): the nominal geometry (2.51-2.52)."""
    half = 0.5 * p[TRACK] * w
    return (v - half) / p[RADIUS], (v + half) / p[RADIUS]


@jit_inline
def body_speeds(p, w_left, w_right):
    """The body speeds (v, w) of wheels turning at (w_L, w_R) on the true geometry (2.53-2.54), plus the
    heading-rate bias."""
    v_left, v_right = w_left * p[TRUE_RADIUS], w_right * p[TRUE_RADIUS]
    return 0.5 * (v_left + v_right), (v_right - v_left) / p[TRUE_TRACK] + p[HEADING_RATE_BIAS]


@jit_inline
def executed(p, v, w):
    """The (v, w) the plant executes for commanded (v, w): wheel speeds of the nominal geometry
    (2.51-2.52) turned back into body speeds (2.53-2.54) on the true wheels, plus the heading-rate bias."""
    w_left, w_right = wheel_targets(p, v, w)
    return body_speeds(p, w_left, w_right)


@jit_inline
def motion(p):
    """(exact arc, kick): whether a plant with parameters p integrates the exact arc and whether it takes a
    kick, the branches of ``move`` (a compiled loop has them as constants, ``sim.cycle.variant``)."""
    return p[EXACT_ARC] != 0.0, p[KICK_STEP] >= 0.0


@jit_inline
def kicked(p, kick, k, x, y, theta):
    """The pose p_(k+1) = (x, y, theta), with the kick added if it falls on it. Without a ``kick``
    (``motion``) nothing is computed; with one the kicked pose is computed at every step and chosen by
    selects (no branch, so that a loop over lanes vectorises with it)."""
    if not kick:
        return x, y, theta
    s, c = vmath.sincos(theta)
    forward, left, turn = p[KICK], p[KICK + 1], p[KICK + 2]
    hit = k + 1 == p[KICK_STEP]
    return (vmath.select(hit, x + (c * forward - s * left), x), vmath.select(hit, y + (s * forward + c * left), y),
            vmath.select(hit, wrap_scalar(theta + turn), theta))


@jit_inline
def move(p, motion, pose, k, v_true, w_true, dt):
    """The pose after step k from ``pose`` at the body speeds executed: the unicycle (2.50), by Euler or
    the exact arc, then the kick if it falls on pose k + 1 (``motion``)."""
    exact_arc, kick = motion
    x, y, theta = unicycle_step(pose[0], pose[1], pose[2], v_true, w_true, dt, exact_arc)
    return kicked(p, kick, k, x, y, theta)


@jit_inline
def kinematic_step(p, motion, pose, k, v, w, dt):
    """Step k of the plant with parameters p (and their ``motion``) from its state, the pose, under the
    command (v, w): the unicycle (2.50) on the executed speeds, then the kick if it falls on pose k + 1."""
    v_true, w_true = executed(p, v, w)
    return move(p, motion, pose, k, v_true, w_true, dt)


@dataclass(frozen=True)
class KinematicPlant:
    """The true robot as the thesis has it: the unicycle on the true wheel geometry, with the
    disturbances of its ``disturbance`` (see the module's docstring); the first plant of the protocol
    (``biotrack.plants.protocol``), compiled."""

    drive: DifferentialDrive
    disturbance: Disturbance = Disturbance()
    exact_arc: bool = False
    dt: float = 0.01
    state_size = 3
    signals = ()

    @property
    def true_drive(self):
        d = self.disturbance
        return DifferentialDrive(self.drive.wheel_radius * (1 + d.wheel_radius_error), self.drive.track_width * (1 + d.track_width_error))

    @property
    def kick_step(self):
        """The step k whose new pose p_(k+1) takes the kick (the first time >= kick_time), or None."""
        if not any(self.disturbance.kick):
            return None
        return max(1, math.ceil(self.disturbance.kick_time / self.dt - 1e-9))

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (slots above)."""
        kick_step = -1 if self.kick_step is None else self.kick_step
        d, true = self.disturbance, self.true_drive
        return spec(KIND, self.exact_arc, self.drive.wheel_radius, self.drive.track_width, true.wheel_radius, true.track_width,
                    d.heading_rate_bias, kick_step, d.kick)
