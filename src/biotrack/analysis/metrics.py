"""Metrics over a simulation, per run and summarised over runs.

The robot starts at rest: accelerations include the step from v = 0 to the first command, so a speed
jump at t = 0 shows in ``peak_accel``; ``command_roughness`` leaves that first step out, to measure the
ripple noise puts on the commands. ``chattering`` counts the sign changes per second of w - w_d, the
turn rate about its feed-forward (on a line, of w itself): a switching law that chatters flips it at
every step.
"""

from dataclasses import dataclass

import numpy as np

from ..geometry import wrap_angle


def _from_rest(u, dt):
    """d/dt of commands (runs, steps) with the robot at rest before the first step."""
    return np.diff(u, axis=1, prepend=0.0) / dt


def _sign_changes_per_second(u, dt):
    """Sign changes per second along each run of (runs, steps); zeros take no sign and are skipped."""
    signs = np.sign(u)
    changes = [np.count_nonzero(np.diff(row[row != 0]) != 0) for row in signs]
    return np.asarray(changes, dtype=float) / (u.shape[1] * dt)


def _position_rmse(a, b):
    """Over the steps where both are finite (a dropped measurement is NaN)."""
    return np.sqrt(np.nanmean(np.sum((a[..., :2] - b[..., :2]) ** 2, axis=-1), axis=1))


def _heading_rmse(a, b):
    d = np.asarray(wrap_angle(a[..., 2] - b[..., 2]))
    return np.sqrt(np.nanmean(d**2, axis=1))


METRICS = {
    "peak_speed": lambda r: r.v.max(axis=1),
    "initial_speed_jump": lambda r: r.v[:, 0],
    "peak_accel": lambda r: np.abs(_from_rest(r.v, r.dt)).max(axis=1),
    "peak_angular_accel": lambda r: np.abs(_from_rest(r.w, r.dt)).max(axis=1),
    "tracking_rmse": lambda r: _position_rmse(r.true_pose, r.reference[None]),
    "steady_tracking_rmse": lambda r: _position_rmse(r.true_pose[:, r.steps // 2 :], r.reference[None, r.steps // 2 :]),
    "final_error": lambda r: np.hypot(*(r.true_pose[:, -1, :2] - r.reference[-1, :2]).T),
    "estimation_rmse": lambda r: _position_rmse(r.estimate, r.true_pose),
    "estimation_heading_rmse": lambda r: _heading_rmse(r.estimate, r.true_pose),
    "measurement_rmse": lambda r: _position_rmse(r.measurement, r.true_pose),
    "measurement_heading_rmse": lambda r: _heading_rmse(r.measurement, r.true_pose),
    "command_roughness": lambda r: np.std(np.diff(r.v, axis=1) / r.dt, axis=1),
    "measurements_used": lambda r: r.status_counts()["used"],
    "measurements_partial": lambda r: r.status_counts()["partial"],
    "measurements_missing": lambda r: r.status_counts()["missing"],
    "measurements_rejected": lambda r: r.status_counts()["rejected"],
    "covariance_repaired": lambda r: r.status_counts()["repaired"],
    "chattering": lambda r: _sign_changes_per_second(r.w - r.w_d[None, :-1], r.dt),
}
"""Each metric's name and its per-run value; positions in metres, speeds in m/s, headings in rad."""

MAY_BE_UNDEFINED = ("measurement_rmse", "measurement_heading_rmse", "command_roughness")
"""Metrics that have no value (NaN) in some sound runs: the raw measurement's errors when every reading
after the first was dropped, and the roughness of a run of one step (no change of command to measure)."""

UNITS = {
    "peak_speed": "m/s",
    "initial_speed_jump": "m/s",
    "peak_accel": "m/s²",
    "peak_angular_accel": "rad/s²",
    "tracking_rmse": "m",
    "steady_tracking_rmse": "m",
    "final_error": "m",
    "estimation_rmse": "m",
    "estimation_heading_rmse": "rad",
    "measurement_rmse": "m",
    "measurement_heading_rmse": "rad",
    "command_roughness": "m/s²",
    "measurements_used": "steps",
    "measurements_partial": "steps",
    "measurements_missing": "steps",
    "measurements_rejected": "steps",
    "covariance_repaired": "steps",
    "chattering": "1/s",
}


def mean_interval(values):
    """Mean of per-run values and the 95% interval of the mean (normal approximation): (mean, lo, hi)."""
    values = np.asarray(values, dtype=float)
    std = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
    half = 1.96 * std / np.sqrt(values.size)
    mean = float(np.mean(values))
    return mean, mean - half, mean + half


@dataclass(frozen=True)
class Metrics:
    """``per_run[name]`` is an array over the runs; ``summary()`` gives mean, std and a 95% interval."""

    per_run: dict

    def mean(self):
        return {k: float(np.mean(v)) for k, v in self.per_run.items()}

    def summary(self):
        """Mean, standard deviation and the 95% interval of the mean (normal approximation) per metric."""
        out = {}
        for name, values in self.per_run.items():
            mean, lo, hi = mean_interval(values)
            std = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
            out[name] = {"mean": mean, "std": std, "ci95": [lo, hi]}
        return out

    def to_dict(self):
        """``{name: {"mean": x, "per_run": [...]}}``, as the CLI's ``--json`` prints it."""
        return {k: {"mean": float(np.mean(v)), "per_run": v.tolist()} for k, v in self.per_run.items()}

    def to_dataframe(self):
        import pandas as pd

        return pd.DataFrame(self.per_run)


def compute_metrics(result):
    return Metrics({name: np.asarray(fn(result), dtype=float) for name, fn in METRICS.items()})
