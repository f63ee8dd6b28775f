"""Scenarios as data: a TOML file names the reference, start pose, controller, filter, noise and horizon.

A scenario loads into frozen, validated records and writes back out unchanged. Every value is checked
where it enters: an unknown key, a wrong type or a value out of range raises one ``ValueError`` that
names the scenario, the dotted key and the rule. The thesis's experiments ship as files in
``biotrack/scenarios`` and are loaded by name (``load_scenario("line-4")``).
"""

import dataclasses
import math
import os
import re
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar, NewType

import numpy as np
import tomli_w

from ..checks import check_number, check_positive
from ..control import MPC, Backstepping, Bioinspired, FeedbackLinearization, SlidingMode
from ..control.limits import CommandLimits
from ..estimation import (
    ON_BAD_COVARIANCE,
    AdaptiveUKF,
    ExtendedKalmanFilter,
    NoFilter,
    ParticleFilter,
    SigmaPoints,
    SmoothVariableStructureFilter,
    SquareRootUKF,
    UnscentedKalmanFilter,
    adaptive,
    check_covariance,
    particle,
    svsf,
)
from ..estimation.models import sensor_models
from ..geometry import wrap_angle
from ..plants.config import PlantConfig
from ..plants.drivetrain import Body
from ..plants.kinematic import Disturbance, KinematicPlant
from ..references import REFERENCE_TYPES, Reference
from ..robot import DifferentialDrive
from ..sensors import SensorConfig
from ..sensors.faults import FaultsConfig
from ..sensors.odometry import OdometryConfig
from . import bounds, presets

Number = float
MAX_STEPS = 10**9
"""The most control steps a scenario may have (T / dt): a run's history takes ~100 bytes a step."""
Covariance = Any  # a number (that variance on each axis), 3 variances, or a 3x3 matrix
PerAxis = NewType("PerAxis", object)  # a number (the same on each axis) or 3 numbers
Vector3 = tuple


def _check_value(key, value, kind):
    """Check one value's type against its field's annotation; returns it as stored."""
    if kind in (float, Number):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{key} must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key} must be an integer, got {value!r}")
        if not -(2**63) <= value < 2**63:
            raise ValueError(f"{key} must be a 64-bit integer (as TOML's are), got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{key} must be a string, got {value!r}")
        return value
    if kind is tuple:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            raise ValueError(f"{key} must be a list of numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            raise ValueError(f"{key} must be finite, got {value!r}")
        return tuple(float(v) for v in value)
    if kind is PerAxis:
        values = value if isinstance(value, (list, tuple)) else [value]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise ValueError(f"{key} must be a finite number or a list of finite numbers, got {value!r}")
        return list(value) if isinstance(value, (list, tuple)) else value
    if kind is Covariance:
        if isinstance(value, bool) or not isinstance(value, (int, float, list, tuple)):
            raise ValueError(f"{key} must be a variance (number), a list of variances or a matrix, got {value!r}")
        if isinstance(value, (list, tuple)):
            rows = [row for row in value if isinstance(row, (list, tuple))]
            if rows and (len(rows) != len(value) or len({len(row) for row in rows}) != 1):
                raise ValueError(f"{key} must be a variance (number), a list of variances or a matrix (a list of equal rows), got {value!r}")
            flat = [v for row in value for v in (row if isinstance(row, (list, tuple)) else [row])]
            if not all(_is_number(v) for v in flat):
                raise ValueError(f"{key} must hold numbers only, got {value!r}")
        return value
    return value


def _dotted(section, key):
    """A key as the messages name it: section.key, the key quoted when it is not a plain word."""
    name = key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else repr(key)
    return name if section is None else f"{section}.{name}"


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _build(cls, data, section):
    """A record of type cls from a TOML table, every key and type checked."""
    if not isinstance(data, dict):
        raise ValueError(f"{section} must be a table, got {data!r}")
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    values = {}
    for key, value in data.items():
        if key not in known:
            raise ValueError(f"{_dotted(section, key)} is not a known key (known: {', '.join(sorted(known))})")
        values[key] = _check_value(f"{section}.{key}", value, known[key].type)
    try:
        return cls(**values)
    except TypeError as exc:  # a required key is missing
        raise ValueError(f"{section}: {exc}") from None


def _plain(value):
    """A value as TOML can write it."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _table(record):
    return {f.name: _plain(getattr(record, f.name)) for f in dataclasses.fields(record) if f.init and getattr(record, f.name) is not None}


@dataclass(frozen=True)
class ControllerConfig:
    """``controller``: which law and all its gains (each law reads the ones it uses).

    backstepping: C1-C3; bioinspired: C2, C3, A, B, D; sliding_mode: K_X, K_theta, eta_X, eta_theta,
    c_Y, switching, boundary_layer; feedback_linearization: lookahead, point_gain; mpc: horizon, step,
    v_min, v_max, w_max, q_position, q_heading, r_speed, r_rate, max_iterations. All: soft_start_tau.
    """

    type: str = "bioinspired"
    # every key with the default of the law that reads it, declared there (a test holds the laws that
    # share a key to one default)
    C1: float = Backstepping.C1
    C2: float = Bioinspired.C2
    C3: float = Bioinspired.C3
    A: float = Bioinspired.A
    B: float = Bioinspired.B
    D: float = Bioinspired.D
    soft_start_tau: float = Bioinspired.soft_start_tau
    K_X: float = SlidingMode.K_X
    K_theta: float = SlidingMode.K_theta
    eta_X: float = SlidingMode.eta_X
    eta_theta: float = SlidingMode.eta_theta
    c_Y: float = SlidingMode.c_Y
    switching: str = SlidingMode.switching
    boundary_layer: float = SlidingMode.boundary_layer
    lookahead: float = FeedbackLinearization.lookahead
    point_gain: float = FeedbackLinearization.point_gain
    horizon: int = MPC.horizon
    step: float = MPC.step
    v_min: float = MPC.v_min
    v_max: float = MPC.v_max
    w_max: float = MPC.w_max
    q_position: float = MPC.q_position
    q_heading: float = MPC.q_heading
    r_speed: float = MPC.r_speed
    r_rate: float = MPC.r_rate
    max_iterations: int = MPC.max_iterations
    TYPES: ClassVar[tuple] = ("backstepping", "bioinspired", "sliding_mode", "feedback_linearization", "mpc")

    def __post_init__(self):
        if self.type not in self.TYPES:
            raise ValueError(f"controller.type must be one of {', '.join(self.TYPES)}, got {self.type!r}")
        check_positive("controller", C1=self.C1, C2=self.C2, C3=self.C3, A=self.A, B=self.B, D=self.D)
        for law in self.TYPES:  # every key is checked, whichever law reads it
            self._build(law)

    def _build(self, law):
        if law == "backstepping":
            return Backstepping(C1=self.C1, C2=self.C2, C3=self.C3, soft_start_tau=self.soft_start_tau)
        if law == "bioinspired":
            return Bioinspired(C2=self.C2, C3=self.C3, A=self.A, B=self.B, D=self.D, soft_start_tau=self.soft_start_tau)
        names = {"sliding_mode": SlidingMode, "feedback_linearization": FeedbackLinearization, "mpc": MPC}
        cls = names[law]
        keys = [f.name for f in dataclasses.fields(cls)]
        return cls(**{k: getattr(self, k) for k in keys})

    def build(self):
        """The controller object of this section's law."""
        return self._build(self.type)


@dataclass(frozen=True)
class NoiseConfig:
    """``noise``: process noise Q added to the pose after each step and measurement noise R (3.13-3.14).

    Both are covariances, i.e. variances: a number (that variance on x, y and theta), a list of three
    variances, or a full 3x3 matrix.
    """

    Q: Covariance = 0.0
    R: Covariance = 0.0

    def __post_init__(self):
        check_covariance("noise.Q", self.Q, 3)
        check_covariance("noise.R", self.R, 3)

    @property
    def Q_matrix(self):
        return check_covariance("noise.Q", self.Q, 3)

    @property
    def R_matrix(self):
        return check_covariance("noise.R", self.R, 3)


@dataclass(frozen=True)
class FilterConfig:
    """``filter``: the estimator in the loop. Q, R and P0 default to the noise's Q and R (matched).

    Each filter reads its own keys: the UKFs the sigma points (``points``, ``kappa``, ``alpha``,
    ``beta``); the SVSF ``psi`` (boundary layer, m, m, rad; default three standard deviations of the
    filter's R per axis), ``gamma`` and ``layer``; the adaptive UKF ``adapt`` and ``forgetting``; the
    particle filter ``particles``, ``resample_threshold``, ``likelihood`` and ``dof``.
    """

    type: str = "none"
    points: str = "julier"
    kappa: float = 1.0
    alpha: float = 1e-3
    beta: float = 2.0
    Q: Covariance = None
    R: Covariance = None
    P0: Covariance = None
    gate_probability: float = None
    on_bad_covariance: str = "repair"
    psi: PerAxis = None
    gamma: float = 0.1
    layer: str = "fixed"
    adapt: str = "Q"
    forgetting: float = 0.99
    particles: int = 500
    resample_threshold: float = 0.5
    likelihood: str = "gaussian"
    dof: float = 4.0
    input: str = "command"
    TYPES: ClassVar[tuple] = ("none", "ekf", "ukf", "svsf", "adaptive_ukf", "particle", "srukf")
    INPUTS: ClassVar[tuple] = ("command", "odometry")

    def __post_init__(self):
        if self.type not in self.TYPES:
            raise ValueError(f"filter.type must be one of {', '.join(self.TYPES)}, got {self.type!r}")
        if self.input not in self.INPUTS:
            raise ValueError(f"filter.input must be one of {', '.join(self.INPUTS)} (what the filter predicts with), got {self.input!r}")
        SigmaPoints(self.points, self.kappa, self.alpha, self.beta).weights(3)
        p = self.gate_probability
        if p is not None and not 0 < p < 1:
            raise ValueError(f"filter.gate_probability must be a probability in (0, 1), got {p!r}")
        if self.on_bad_covariance not in ON_BAD_COVARIANCE:
            raise ValueError(f"filter.on_bad_covariance must be 'repair' or 'raise', got {self.on_bad_covariance!r}")
        for name in ("Q", "P0"):  # R is the sensor's size: ``build`` checks it against the sensor
            if getattr(self, name) is not None:
                check_covariance(f"filter.{name}", getattr(self, name), 3)
        # every key is checked, whichever filter reads it
        svsf.check_settings(self.psi, self.gamma, self.layer, 3)
        adaptive.check_settings(self.adapt, self.forgetting)
        particle.check_settings(self.particles, self.resample_threshold, self.likelihood, self.dof)

    def build(self, noise: NoiseConfig, sensor: SensorConfig = None):
        """The filter object, with noise's Q and the sensor's R (``noise.R`` for the pose sensor) where this
        section gives none; its measurement model the sensor's (``sensor_models``: the first part's)."""
        sensor = SensorConfig() if sensor is None else sensor
        Q = noise.Q if self.Q is None else self.Q
        if self.type == "none":
            return NoFilter()
        if self.R is not None:
            where, R = "filter.R", self.R
        else:
            where, R = ("filter.R (taken from noise.R)", noise.R) if sensor.type == "pose" else ("filter.R (taken from sensor.R)", sensor.R)
        R = check_covariance(where, R, sensor.kind.SIZE)
        if np.linalg.eigvalsh(R).min() <= 0:
            raise ValueError(f"{where} must be positive definite for the {self.type.upper()}")
        model = sensor_models(sensor)[0]
        health = {"gate_probability": self.gate_probability, "on_bad_covariance": self.on_bad_covariance}
        if self.type == "ekf":
            return ExtendedKalmanFilter(model=model, Q=Q, R=R, **health)
        if self.type == "svsf":
            psi = 3.0 * np.sqrt(np.diag(R)) if self.psi is None else self.psi
            return SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=psi, gamma=self.gamma, layer=self.layer, **health)
        if self.type == "particle":
            return ParticleFilter(
                model=model, Q=Q, R=R, particles=self.particles, resample_threshold=self.resample_threshold,
                likelihood=self.likelihood, dof=self.dof, **health,
            )
        points = SigmaPoints(self.points, self.kappa, self.alpha, self.beta)
        if self.type == "adaptive_ukf":
            return AdaptiveUKF(model=model, Q=Q, R=R, points=points, adapt=self.adapt, forgetting=self.forgetting, **health)
        kind = SquareRootUKF if self.type == "srukf" else UnscentedKalmanFilter
        return kind(model=model, Q=Q, R=R, points=points, **health)

    def initial_covariance(self, noise: NoiseConfig, sensor: SensorConfig = None, start_std=(0.0, 0.0, 0.0)):
        """P0: given, or, where the filter starts from the first reading (the thesis's sensor), the
        measurement covariance; where it starts from the start pose (any other sensor), the start's
        spread (``disturbance.start_std`` squared, at least ``START_VARIANCE``)."""
        if self.P0 is not None:
            return check_covariance("filter.P0", self.P0, 3)
        if sensor is not None and not sensor.is_thesis:
            return np.diag(np.maximum(np.square(start_std), START_VARIANCE))
        return check_covariance("noise.R", noise.R if self.R is None else self.R, 3)


START_VARIANCE = 1e-6
"""The least variance of the default P0 of a filter that starts from the start pose (1 mm, 1 mrad)."""


@dataclass(frozen=True)
class RobotConfig:
    """``robot``: wheel geometry (2.51-2.54), the plant's integrator ("euler", the thesis, or "exact_arc"),
    and the body the dynamic and MuJoCo plants move (``plants.drivetrain.Body``).

    The thesis gives no mass: the defaults are a 4 kg robot of its geometry (a 0.3 m square box's yaw
    inertia, m (0.3^2 + 0.3^2) / 12 = 0.06 kg m^2; a 0.2 kg disc wheel, 2.5e-4 kg m^2). ``preset`` names
    a real robot (``biotrack.scenario.presets``) whose published numbers fill every key not given; ``max_speed``
    (m/s) is the speed its maker publishes (None: not known), which studies scale their references to.
    """

    preset: str = None
    wheel_radius: float = 0.05
    track_width: float = 0.3
    integrator: str = "euler"
    mass: float = 4.0
    yaw_inertia: float = 0.06
    com_offset: float = 0.0
    wheel_inertia: float = 2.5e-4
    max_speed: float = None

    def __post_init__(self):
        DifferentialDrive(self.wheel_radius, self.track_width)  # checks the geometry
        if self.integrator not in ("euler", "exact_arc"):
            raise ValueError(f"robot.integrator must be 'euler' or 'exact_arc', got {self.integrator!r}")
        if self.preset is not None and self.preset not in presets.PRESETS:
            raise ValueError(f"robot.preset must be one of {', '.join(presets.PRESETS)}, got {self.preset!r}")
        if self.max_speed is not None and not self.max_speed > 0:
            raise ValueError(f"robot.max_speed must be a speed > 0 (m/s), got {self.max_speed!r}")
        _ = self.body  # checks the body

    @property
    def drive(self):
        return DifferentialDrive(self.wheel_radius, self.track_width)

    @property
    def body(self):
        return Body(self.mass, self.yaw_inertia, self.com_offset, self.wheel_inertia)


DEFAULT_SEED = 0
"""The seed every command and function uses when none is given (a scenario's, a suite's, the report's)."""


class IgnoredKeyWarning(UserWarning):
    """A scenario key set to a value that nothing in the scenario reads: the law, filter or plant chosen
    ignores it (another one would read it), so it changes nothing."""


_FILTER_SHARED = ("Q", "R", "P0", "gate_probability", "on_bad_covariance", "input")
_SIGMA = ("points", "kappa", "alpha", "beta")
READERS = {
    "controller": {law: tuple(f.name for f in dataclasses.fields(cls) if f.init) for law, cls in
                   (("backstepping", Backstepping), ("bioinspired", Bioinspired), ("sliding_mode", SlidingMode),
                    ("feedback_linearization", FeedbackLinearization), ("mpc", MPC))},
    "filter": {"none": (), "ekf": _FILTER_SHARED, "ukf": _FILTER_SHARED + _SIGMA, "srukf": _FILTER_SHARED + _SIGMA,
               "adaptive_ukf": _FILTER_SHARED + _SIGMA + ("adapt", "forgetting"), "svsf": _FILTER_SHARED + ("psi", "gamma", "layer"),
               "particle": tuple(k for k in _FILTER_SHARED if k != "gate_probability") + ("particles", "resample_threshold", "likelihood", "dof")},
}
"""section -> its type -> the keys that type reads (besides ``type``): a key set for a type that does not read
it is an ``IgnoredKeyWarning``."""
_READ_ONLY_WITH = {  # (section, key): (the key it depends on, the value that makes it read)
    ("filter", "alpha"): ("points", "merwe"),
    ("filter", "beta"): ("points", "merwe"),
    ("filter", "dof"): ("likelihood", "student_t"),
    ("controller", "boundary_layer"): ("switching", "saturation"),
}
BODY_KEYS = ("mass", "yaw_inertia", "com_offset", "wheel_inertia")
"""The ``robot`` keys that only the plants with a body read (``plant.type`` dynamic and mujoco)."""


def _names(kinds, noun):
    kinds = [repr(k) for k in kinds]
    return f"{kinds[0]} {noun}" if len(kinds) == 1 else f"{', '.join(kinds[:-1])} and {kinds[-1]} {noun}s"


def _why_ignored(sc, section, key):
    """None when ``sc`` reads ``section.key``; else what would read it, and what the scenario runs instead."""
    if section in READERS:
        chosen = getattr(sc, section).type
        if key not in READERS[section][chosen]:
            users = [kind for kind, keys in READERS[section].items() if key in keys]
            noun = "controller" if section == "controller" else "filter"
            every = section == "filter" and set(users) == set(READERS["filter"]) - {"none"}
            who = "every filter" if every else f"the {_names(users, noun)}"
            return f"it is read by {who}, and this scenario's {section}.type is {chosen!r}"
        if (section, key) in _READ_ONLY_WITH:
            other, value = _READ_ONLY_WITH[section, key]
            if getattr(getattr(sc, section), other) != value:
                return f"it is read with {section}.{other} = {value!r} only, and this scenario's is {getattr(getattr(sc, section), other)!r}"
        return None
    if section == "robot" and key in BODY_KEYS and sc.plant_config.type not in ("dynamic", "mujoco"):
        return f"the body is read by the 'dynamic' and 'mujoco' plants, and this scenario's plant.type is {sc.plant_config.type!r}"
    if section == "odometry" and sc.filter.input != "odometry":
        return f"it is read by a filter that predicts with the odometry (filter.input = 'odometry'), and this scenario's filter.input is {sc.filter.input!r}"
    return None


_DEFAULT_RECORDS = {"controller": ControllerConfig, "filter": FilterConfig, "robot": RobotConfig, "odometry": OdometryConfig}


def _deciding(section, key):
    """The keys that decide whether ``section.key`` is read."""
    if section in READERS:
        other = _READ_ONLY_WITH.get((section, key))
        return (f"{section}.type",) + ((f"{section}.{other[0]}",) if other else ())
    return ("plant.type",) if section == "robot" else ("filter.input",)


def ignored_keys(sc, doc, given=(), overridden=None):
    """[(dotted key, why)] of the keys of ``doc`` (a scenario's document, before a robot preset fills it)
    that nothing in ``sc`` reads: any named in ``given`` (the keys a caller set, as ``--set`` does), and
    those the document sets to a value other than their default, unless the key that decides whether they
    are read is among ``overridden`` (default ``given``: a document written for one law, switched to
    another by an override, is not at fault for the gains the other ignores)."""
    overridden = set(given if overridden is None else overridden)
    found = []
    for section, record in _DEFAULT_RECORDS.items():
        table = doc.get(section)
        if not isinstance(table, dict):
            continue
        defaults = {f.name: _plain(f.default) for f in dataclasses.fields(record) if f.init and f.default is not dataclasses.MISSING}
        for key, value in table.items():
            dotted = f"{section}.{key}"
            if key == "type" or key not in defaults:
                continue
            deciding = _deciding(section, key)  # set by an override of the key or of its whole section
            if dotted not in given and (value == defaults[key] or any(k in overridden or k.split(".")[0] in overridden for k in deciding)):
                continue
            why = _why_ignored(sc, section, key)
            if why:
                found.append((dotted, f"{dotted} changes nothing: {why}"))
    return found


@dataclass(frozen=True)
class Scenario:
    """One experiment: reference, start pose [x, y, theta], horizon T and step dt (s), components, seed."""

    name: str
    reference: Reference
    start: Vector3
    T: float = 10.0
    dt: float = 0.01
    seed: int = DEFAULT_SEED
    description: str = ""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    disturbance: Disturbance = field(default_factory=Disturbance)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    limits: CommandLimits = field(default_factory=CommandLimits)
    plant_config: PlantConfig = field(default_factory=PlantConfig)  # the ``plant`` section
    sensor: SensorConfig = field(default_factory=SensorConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)

    def __post_init__(self):
        start = np.asarray(self.start, dtype=float)
        if start.shape != (3,):
            raise ValueError(f"start must be a pose [x, y, theta], got {self.start!r}")
        if not np.all(np.isfinite(start)):
            raise ValueError(f"start must be finite, got {self.start!r}")
        object.__setattr__(self, "start", tuple(float(v) for v in start))
        for name in ("T", "dt"):
            check_number(name, getattr(self, name), above=0)
        if self.dt > self.T:
            raise ValueError(f"dt must not exceed T, got dt = {self.dt!r} and T = {self.T!r}")
        steps = self.T / self.dt
        if not steps <= MAX_STEPS:
            raise ValueError(f"T / dt must be at most {MAX_STEPS:.0e} steps, got T = {self.T!r} and dt = {self.dt!r}")
        if abs(steps - round(steps)) > 1e-6 * steps:
            raise ValueError(f"T must be a whole number of steps dt, got T = {self.T!r} and dt = {self.dt!r} (T / dt = {steps:.6g})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        self.sensor.check_timing(self.dt, self.T)
        self.odometry.check_timing(self.dt, self.T)
        if self.filter.input == "odometry" and self.filter.type == "none":
            raise ValueError("filter.input 'odometry' is what a filter predicts with: it needs a filter (filter.type is 'none')")
        self.filter.build(self.noise, self.sensor)  # each component's own rules first, then the physical bounds
        if not self.sensor.reads_pose and self.filter.type == "none":
            raise ValueError(f"filter.type 'none' runs the controller on the raw reading, which must be the pose; "
                             f"the {self.sensor.type} sensor needs a filter")
        bounds.check_scenario(self)
        if any(self.disturbance.kick) and self.disturbance.kick_time > self.T:
            raise ValueError(f"disturbance.kick_time must not exceed T, got {self.disturbance.kick_time!r} and T = {self.T!r}")
        if any(self.disturbance.estimate_offset) and self.filter.type == "none":
            raise ValueError("disturbance.estimate_offset offsets the filter's first estimate: it needs a filter (filter.type is 'none')")
        if self.plant_config.latency > self.steps:
            raise ValueError(f"plant.latency must be at most the run's {self.steps} steps (T / dt): a command that waits "
                             f"longer is never executed, got {self.plant_config.latency}")
        _ = self.plant  # the plant's own rules (its limits against its step)

    @property
    def plant(self):
        """The true robot this scenario's loop drives: the kinematic plant (nominal geometry, integrator,
        disturbances), or the physical plant of the ``plant`` section around it (``plants.config``)."""
        kinematic = KinematicPlant(self.robot.drive, self.disturbance, self.robot.integrator == "exact_arc", self.dt)
        return self.plant_config.build(self.robot, kinematic)

    @property
    def steps(self):
        """Number of control steps, T / dt."""
        return int(round(self.T / self.dt))

    def build_filter(self):
        """The filter object of the ``filter`` section, on this scenario's sensor."""
        return self.filter.build(self.noise, self.sensor)

    @property
    def start_estimate(self):
        """The filter's first estimate where the sensor reads no pose to start from (any sensor but the
        thesis's): the start pose offset by ``disturbance.estimate_offset``, the heading wrapped."""
        x, y, theta = np.add(self.start, self.disturbance.estimate_offset)
        return float(x), float(y), float(wrap_angle(theta))

    @property
    def initial_covariance(self):
        """The filter's P0 (``FilterConfig.initial_covariance``)."""
        return self.filter.initial_covariance(self.noise, self.sensor, self.disturbance.start_std)

    # ---- data in and out ---------------------------------------------------------------------

    @classmethod
    def from_dict(cls, doc, source="<dict>", given=(), overridden=None):
        """Build from a TOML document; errors name ``source``, the dotted key and the rule. A key that
        nothing in the scenario reads is an ``IgnoredKeyWarning`` naming it and what would read it
        (``ignored_keys``: the keys named in ``given``, the keys the caller set, and those the document
        sets away from their defaults)."""
        try:
            sc = cls._from_dict(doc)
        except ValueError as exc:
            raise ValueError(f"scenario {source}: {exc}") from None
        for _, message in ignored_keys(sc, doc, given, overridden):
            warnings.warn(f"scenario {source}: {message}", IgnoredKeyWarning, stacklevel=3)
        return sc

    @classmethod
    def _from_dict(cls, doc):
        if not isinstance(doc, dict):
            raise ValueError("a scenario must be a table")
        _check_depth(doc)
        doc = dict(doc)
        sections = {"controller": ControllerConfig, "filter": FilterConfig, "noise": NoiseConfig, "robot": RobotConfig,
                    "disturbance": Disturbance, "faults": FaultsConfig, "limits": CommandLimits, "sensor": SensorConfig,
                    "odometry": OdometryConfig}
        robot, plant = presets.fill(doc.pop("robot", {}), doc.pop("plant", {}))
        doc.update(robot=robot)
        values = {name: _build(kind, doc.pop(name, {}), name) for name, kind in sections.items()}
        values["plant_config"] = _build(PlantConfig, plant, "plant")
        ref = doc.pop("reference", None)
        if not isinstance(ref, dict) or "type" not in ref:
            raise ValueError(f"reference must be a table with a type ({', '.join(REFERENCE_TYPES)})")
        ref = dict(ref)
        kind = ref.pop("type")
        if not isinstance(kind, str) or kind not in REFERENCE_TYPES:
            raise ValueError(f"reference.type must be one of {', '.join(REFERENCE_TYPES)}, got {kind!r}")
        values["reference"] = _build(REFERENCE_TYPES[kind], ref, "reference")
        if "start" not in doc:
            raise ValueError("start is required: the robot's pose [x, y, theta]")
        top = {"name": str, "start": tuple, "T": float, "dt": float, "seed": int, "description": str}
        for key, value in doc.items():
            if key not in top:
                known = sorted([*top, "reference", "plant", *sections])
                raise ValueError(f"{_dotted(None, key)} is not a known key (known: {', '.join(known)})")
            values[key] = _check_value(key, value, top[key])
        values.setdefault("name", "scenario")
        return cls(**values)

    def to_dict(self):
        """The TOML document of this scenario (``from_dict(to_dict())`` gives it back)."""
        doc = {"name": self.name}
        if self.description:
            doc["description"] = self.description
        doc.update(start=list(self.start), T=self.T, dt=self.dt, seed=self.seed)
        doc["reference"] = {"type": self.reference.type, **_table(self.reference)}
        for name in ("controller", "filter", "noise"):
            doc[name] = _table(getattr(self, name))
        doc["robot"], plant = presets.unfill(_table(self.robot), _table(self.plant_config), vars(RobotConfig()))
        plant = {k: v for k, v in plant.items() if k == "type" or v != _table(PlantConfig()).get(k)}
        if plant != {"type": "kinematic"}:
            doc["plant"] = plant
        if not self.disturbance.is_default:
            doc["disturbance"] = _table(self.disturbance)
        if self.limits.active:
            doc["limits"] = _table(self.limits)
        if not self.odometry.is_default:
            doc["odometry"] = _table(self.odometry)
        if self.sensor != SensorConfig():  # the type and the keys it changes
            defaults = _table(SensorConfig())
            doc["sensor"] = {k: v for k, v in _table(self.sensor).items() if k == "type" or defaults.get(k) != v}
        if self.faults.active:  # only the faults that are on
            off = _table(FaultsConfig())
            doc["faults"] = {k: v for k, v in _table(self.faults).items() if off.get(k) != v}
        return doc

    def to_toml(self):
        return tomli_w.dumps(self.to_dict())

    def save(self, path):
        Path(path).write_text(self.to_toml())

    def with_overrides(self, overrides):
        """A new scenario with dotted keys set, e.g. ``{"controller.type": "backstepping"}``.

        A new ``robot.preset`` fills every robot key this scenario leaves at its default or its old preset's value."""
        doc = self.to_dict()
        if "robot.preset" in overrides:
            doc["robot"] = presets.unfill(doc["robot"], {}, vars(RobotConfig()), always=())[0]
        return Scenario.from_dict(apply_overrides(doc, overrides), source=repr(self.name), given=tuple(overrides))


def apply_overrides(doc, overrides):
    """A copy of the document with each dotted key set to its value."""
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in doc.items()}
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise ValueError(f"--set: {key!r} is not a dotted key")
        table = doc
        for part in parts[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise ValueError(f"--set: {key!r}: {part} is not a table")
        table[parts[-1]] = value
    return doc


def parse_value(text):
    """A ``--set`` value: a TOML value (number, list, true/false, quoted string) or else a bare string.

    A value nested more than ``MAX_DEPTH`` deep is refused (a ValueError), as in a file."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ValueError(f"the value nests lists or tables too deeply (at most {MAX_DEPTH} levels)") from None
    _check_depth({"v": value}, lambda path: "the value")
    return value


MAX_DEPTH = 8
"""The deepest nesting of tables and lists a scenario or suite document may have (a matrix in a table
in the document is 3 deep)."""


def _check_depth(doc, name=lambda path: ".".join(path)):
    """Refuse (ValueError naming the key) a document nested deeper than ``MAX_DEPTH``, without recursion."""
    stack = [(doc, (), 0)]
    while stack:
        value, path, depth = stack.pop()
        if isinstance(value, (dict, list, tuple)):
            if depth >= MAX_DEPTH:
                raise ValueError(f"{name(path)} nests lists or tables too deeply (at most {MAX_DEPTH} levels)")
            items = value.items() if isinstance(value, dict) else enumerate(value)
            stack.extend((v, path + (str(k),) if isinstance(value, dict) else path, depth + 1) for k, v in items)


def shipped_names(folder):
    """Names of the TOML files shipped in ``biotrack/<folder>``."""
    root = resources.files("biotrack") / folder
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def read_document(folder, kind, name_or_path):
    """(source, TOML document) of a file shipped in ``biotrack/<folder>`` by name, or of a path.

    ``kind`` ("scenario", "suite") names the thing in the errors.
    """
    text = str(name_or_path)
    plain = isinstance(name_or_path, str) and re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", text) and ".." not in text
    shipped = resources.files("biotrack") / folder / f"{text}.toml"
    if plain and shipped.is_file():  # a shipped name is a plain name: never a path out of the folder
        source, content = repr(text), shipped.read_text()
    elif Path(text).is_file():
        source = f"file '{text}'"
        try:
            content = Path(text).read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{kind} {source}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    else:
        raise ValueError(f"{kind} {text!r}: no such shipped {kind} ({', '.join(shipped_names(folder))}) or file")
    try:
        doc = tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{kind} {source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ValueError(f"{kind} {source}: nests lists or tables too deeply (at most {MAX_DEPTH} levels)") from None
    try:
        _check_depth(doc)
    except ValueError as exc:
        raise ValueError(f"{kind} {source}: {exc}") from None
    return source, doc


def shipped_scenarios():
    """Names of the scenarios shipped with biotrack (the thesis's experiments)."""
    return shipped_names("scenarios")


def load_scenario(name_or_path: "str | os.PathLike", overrides: "dict | None" = None) -> "Scenario":
    """A shipped scenario by name (see ``shipped_scenarios()``) or a TOML file by path."""
    if isinstance(name_or_path, Scenario):
        return name_or_path.with_overrides(overrides) if overrides else name_or_path
    source, doc = read_document("scenarios", "scenario", name_or_path)
    if overrides:
        doc = apply_overrides(doc, overrides)
    return Scenario.from_dict(doc, source=source, given=tuple(overrides or ()))
