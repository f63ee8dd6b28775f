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
leaves every other draw unchanged (a mismatched run and a clean run share their noise).
"""

import math
from dataclasses import dataclass

import numpy as np

from .geometry import wrap_angle
from .noise import run_generator
from .robot import DifferentialDrive
from .robot import step as unicycle_step

START_STREAM, PROCESS_TAIL_STREAM, MEASUREMENT_TAIL_STREAM = 1, 2, 3
"""The disturbance streams of a run (stream 0 is its Gaussian process and measurement noise)."""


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


def _student_t_scale(seed, runs, steps, dof, stream):
    """(runs, steps + 1) factors sqrt((nu - 2) / chi2_nu) turning unit Gaussian vectors into unit-covariance t."""
    if dof == 0:
        return None
    return np.stack([np.sqrt((dof - 2.0) / run_generator(seed, int(r), stream).chisquare(dof, steps + 1)) for r in runs])


@dataclass(frozen=True)
class Plant:
    """The true robot: nominal and true wheel geometry, its integrator and its disturbances."""

    drive: DifferentialDrive
    disturbance: Disturbance = Disturbance()
    exact_arc: bool = False
    dt: float = 0.01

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

    def executed(self, v, w):
        """The (v, w) the plant executes for commanded (v, w): nominal wheel speeds on the true wheels."""
        v_true, w_true = self.true_drive.body_speeds(*self.drive.wheel_speeds(v, w))
        return v_true, w_true + self.disturbance.heading_rate_bias

    def step(self, pose, v, w, k):
        """The true pose after step k from poses (runs, 3) under commands (runs,); the kick included."""
        out = unicycle_step(pose, *self.executed(v, w), self.dt, self.exact_arc)
        if k + 1 == self.kick_step:
            forward, left, turn = self.disturbance.kick
            c, s = np.cos(out[:, 2]), np.sin(out[:, 2])
            out[:, 0] += c * forward - s * left
            out[:, 1] += s * forward + c * left
            out[:, 2] = wrap_angle(out[:, 2] + turn)
        return out

    def start_poses(self, start, seed, runs):
        """Each run's start pose (runs, 3): ``start``, spread by ``start_std`` from the run's own stream."""
        std = np.asarray(self.disturbance.start_std)
        poses = np.broadcast_to(np.asarray(start, dtype=float), (len(runs), 3)).copy()
        if np.any(std > 0):
            poses += std * np.stack([run_generator(seed, int(r), START_STREAM).standard_normal(3) for r in runs])
            poses[:, 2] = wrap_angle(poses[:, 2])
        return poses

    def noise_draws(self, draws, seed, runs):
        """Unit draws (runs, steps + 1, 6) [process 3, measurement 3] with the heavy tails asked for."""
        d = self.disturbance
        steps = draws.shape[1] - 1
        out = draws.copy()
        for cols, dof, stream in ((slice(0, 3), d.process_dof, PROCESS_TAIL_STREAM), (slice(3, 6), d.measurement_dof, MEASUREMENT_TAIL_STREAM)):
            scale = _student_t_scale(seed, runs, steps, dof, stream)
            if scale is not None:
                out[..., cols] *= scale[..., None]
        return out

    def initial_estimate(self, z0):
        """The filter's first estimate: the first measurement, off by ``estimate_offset``."""
        x = z0 + np.asarray(self.disturbance.estimate_offset)
        x[:, 2] = wrap_angle(x[:, 2])
        return x
