"""Choosing a replay's settings on one log, to be judged on another.

``tune`` searches the settings a localizer is tuned by (how the robot answers its commands, the process
noise, the camera's spread and its growth with range, the gate) for the lowest mean position RMSE over
the robots it is given, among the settings that are honest about it: a pooled NEES inside
``NEES_BAND`` and the true position inside the 95% ellipse at least ``INSIDE_95`` of the time (margins
inside the band a consistent filter gives, so that what it chooses stays consistent on data it has not
seen). It runs in two rounds, each one call of the compiled replay (a lane per robot and candidate): a
random draw over ``SPACE``, then draws about the best few. The data it chose on is named in the result:
report the settings on other data (``biotrack replay TEST --tune TRAIN``), never on that.

How the robot answers its commands (``replay.command_scale`` and ``command_lag``) is by default not
searched but fitted on the same robots by ``identify`` (the commands against the ground truth: physics,
which the search would otherwise trade against the noises to fit the training robots' particular errors).
On MRCLAM Dataset 6, choosing on 3 robots and judging on the other 2 over all 10 splits, this cut the
held-out position RMSE from 0.205 m (0.123 to 0.429) with the scale and lag searched to 0.151 m (0.126 to
0.190), the NEES from 4.38 to 3.38 (``docs/replay.md``, ``benchmarks/tune_cross_validation.py``).
"""

import dataclasses
import math
import warnings

import numpy as np

from . import replay as replays

SPACE = {
    "replay.command_scale": ((0.8, 1.1), (0.8, 1.1)),
    "replay.command_lag": (0.0, 0.5),
    "position_noise": (1e-6, 1e-3),  # m^2/s, each axis
    "heading_noise": (1e-5, 1e-1),  # rad^2/s
    "range_std": (0.003, 0.3),  # m
    "bearing_std": (0.003, 0.1),  # rad
    "sensor.range_std_slope": (0.0, 0.25),
    "filter.gate_probability": (0.99, 0.999, 0.9999),
}
"""Where the search draws: linear ranges for scales, lag and slope, log-uniform for the noises, a choice of gates."""
NEES_BAND = (2.5, 4.5)
INSIDE_95 = 0.9


@dataclasses.dataclass
class TuneResult:
    """The settings chosen (``overrides``, dotted keys), their metrics on the data chosen on, every
    candidate's (overrides, mean metrics), and what that data was."""

    overrides: dict
    metrics: dict
    candidates: list
    chosen_on: str

    def to_toml(self):
        """The settings as a fragment ``biotrack replay --settings`` takes, with where they were chosen."""
        lines = [f"# replay settings chosen by biotrack's tune on {self.chosen_on}:",
                 f"# position RMSE {self.metrics['position_rmse']:.4f} m, NEES {self.metrics['nees']:.3f}, "
                 f"inside 95% {self.metrics['inside_95']:.3f} there; judge them on other data"]
        sections = {}
        for key, value in self.overrides.items():
            section, _, name = key.partition(".")
            sections.setdefault(section, {})[name] = value
        for section, keys in sections.items():
            lines.append(f"\n[{section}]")
            lines += [f"{k} = {_toml(v)}" for k, v in keys.items()]
        return "\n".join(lines) + "\n"


def _toml(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _overrides(filter_type, dt, s_v, s_w, lag, q_pos, q_head, r_range, r_bearing, slope, gate):
    return {"filter.type": filter_type, "replay.command_scale": [s_v, s_w], "replay.command_lag": lag,
            "filter.Q": [q_pos * dt, q_pos * dt, q_head * dt], "sensor.R": [r_range**2, r_bearing**2],
            "sensor.range_std_slope": slope, "filter.gate_probability": gate}


def _draw(rng, filter_type, dt):
    (sv, sw), gates = SPACE["replay.command_scale"], SPACE["filter.gate_probability"]
    return (float(rng.uniform(*sv)), float(rng.uniform(*sw)), float(rng.uniform(*SPACE["replay.command_lag"])),
            _log_uniform(rng, *SPACE["position_noise"]), _log_uniform(rng, *SPACE["heading_noise"]),
            _log_uniform(rng, *SPACE["range_std"]), _log_uniform(rng, *SPACE["bearing_std"]),
            float(rng.uniform(*SPACE["sensor.range_std_slope"])), float(gates[rng.integers(len(gates))]))


def _near(rng, p, spread):
    """A draw about the point p (the parameters of ``_draw``), kept inside ``SPACE``."""
    (sv, sw) = SPACE["replay.command_scale"]
    clip = lambda v, lo, hi: float(min(max(v, lo), hi))  # noqa: E731
    log_near = lambda v, lo, hi: clip(v * math.exp(rng.normal(0, spread)), lo, hi)  # noqa: E731
    gates = SPACE["filter.gate_probability"]
    return (clip(p[0] + rng.normal(0, 0.02 * spread / 0.3), *sv), clip(p[1] + rng.normal(0, 0.02 * spread / 0.3), *sw),
            clip(p[2] + rng.normal(0, 0.05 * spread / 0.3), *SPACE["replay.command_lag"]),
            log_near(p[3], *SPACE["position_noise"]), log_near(p[4], *SPACE["heading_noise"]), log_near(p[5], *SPACE["range_std"]),
            log_near(p[6], *SPACE["bearing_std"]), clip(p[7] + rng.normal(0, 0.03 * spread / 0.3), *SPACE["sensor.range_std_slope"]),
            float(gates[rng.integers(len(gates))]) if rng.random() < 0.3 else p[8])


def _score(m):
    """Lower is better: the RMSE where the filter is honest about it, else a penalty that grows with how far it is not."""
    lo, hi = NEES_BAND
    off = max(0.0, lo - m["nees"], m["nees"] - hi) / hi + max(0.0, INSIDE_95 - m["inside_95"])
    return m["position_rmse"] + (10.0 * (1.0 + off) if off > 0 else 0.0)


MOTION = ("identify", "search")
MOTION_KEYS = ("replay.command_scale", "replay.command_lag")


def tune(dataset, robots=None, samples=400, seed=0, filter_type="ukf", base=None, motion="identify"):
    """Settings for ``filter_type`` chosen on ``robots`` of ``dataset`` (``samples`` candidates in all, half
    drawn at random, half about the best); a ``TuneResult``. ``base``: overrides every candidate shares,
    held as given (a key of ``SPACE`` it gives is not searched). ``motion``: "identify" (default) holds the
    command scale and lag ``identify`` fits on the same robots (the module says why; where the logs are too
    short for it, a warning says so and they are searched), "search" draws them with the rest."""
    if not (isinstance(samples, int) and samples >= 4):
        raise ValueError(f"samples must be a whole number >= 4, got {samples!r}")
    if filter_type not in replays.COMPILED:
        raise ValueError(f"filter_type must be one the compiled replay runs ({', '.join(replays.COMPILED)}), got {filter_type!r}")
    if motion not in MOTION:
        raise ValueError(f"motion must be one of {', '.join(map(repr, MOTION))}, got {motion!r}")
    base = dict(base or {})
    if motion == "identify" and not all(key in base for key in MOTION_KEYS):
        base = {**identified_motion(dataset, robots), **base}
    dt = replays.settings(base, dataset).scenario.dt
    rng = np.random.default_rng(seed)
    first = [_draw(rng, filter_type, dt) for _ in range(samples // 2)]
    scored = _evaluate(dataset, robots, first, filter_type, dt, base)
    best = sorted(scored, key=lambda c: _score(c[1]))[:5]
    second = [_near(rng, best[i % len(best)][0], 0.3 if i % 2 else 0.1) for i in range(samples - len(first))]
    scored += _evaluate(dataset, robots, second, filter_type, dt, base)
    point, metrics = min(scored, key=lambda c: _score(c[1]))
    numbers = [r.number for r in dataset.robots] if robots is None else list(robots)
    where = f"{dataset.path.name}, robots {', '.join(map(str, numbers))}"
    return TuneResult({**_overrides(filter_type, dt, *point), **base}, metrics,
                      [({**_overrides(filter_type, dt, *p), **base}, m) for p, m in scored], where)


def _evaluate(dataset, robots, points, filter_type, dt, base):
    result = replays.replay(dataset, robots, [{**_overrides(filter_type, dt, *p), **base} for p in points])
    return [(p, result.metrics(i)["mean"]) for i, p in enumerate(points)]


def identified_motion(dataset, robots=None):
    """The command scale and lag ``identify`` fits on ``robots`` of ``dataset`` (no interval), as replay
    overrides; none (a warning says why) where the logs are too short to fit them."""
    from .identify import _round, identify

    try:
        fitted = identify(dataset, robots, bootstrap=0).values
    except ValueError as exc:
        warnings.warn(f"tune: the command scale and lag are searched, not identified: {exc}", RuntimeWarning, stacklevel=3)
        return {}
    s_v, s_w, lag = (fitted[k].value for k in ("s_v", "s_w", "lag"))
    lo, hi = SPACE["replay.command_lag"]
    return {"replay.command_scale": [_round(s_v), _round(s_w)], "replay.command_lag": _round(min(max(lag, lo), hi))}
