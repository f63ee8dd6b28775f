"""The sections of the reproduction report: each names the simulations it needs and builds its part.

A section is a ``SectionBuilder``: ``simulations(config)`` lists the ``Simulation`` records it needs (shared
by key with other sections), ``build(results, config)`` turns their results into text, tables, figures,
the numbers for metrics.json and, for a claim, a verdict derived from those numbers by the rule it states.
To add a section, write the two functions and append a builder to ``SECTIONS`` (or pass your own list to
``biotrack.report.reproduce``).
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.metrics import position_error
from ..scenario import DEFAULT_SEED
from . import figures
from .document import Figure, Section, Table, Text, Verdict
from .experiments import (
    CONTROLLERS,
    STEADY_FROM,
    Simulation,
    controller_pair,
    initial_along_track_error,
    lateral_sweep,
    linear_fit,
    noise_pair,
    relative_error,
    sci,
    steady_state,
    summarise,
)


@dataclass(frozen=True)
class ReportConfig:
    """Monte Carlo runs per noise setting, the seed, the claim-1 sweep, claim 5's long horizon (s) and the
    folder of a MRCLAM dataset to replay (``mrclam``: ``biotrack data fetch mrclam 6``; None: the section
    on a real robot's log says how to get it)."""

    runs: int = 200
    seed: int = DEFAULT_SEED
    lateral_errors: tuple = tuple(0.5 + 0.25 * i for i in range(15))  # 0.5 .. 4 m in steps of 0.25
    long_horizon: float = 30.0
    mrclam: str | None = None

    def __post_init__(self):
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 2:
            raise ValueError(f"runs must be an integer >= 2 (a Monte Carlo interval needs two runs), got {self.runs!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        errors = tuple(float(e) for e in self.lateral_errors)
        if len(errors) < 2 or len(set(errors)) != len(errors) or not all(math.isfinite(e) and e > 0 for e in errors):
            raise ValueError(f"lateral_errors must be at least two distinct finite values > 0, got {self.lateral_errors!r}")
        object.__setattr__(self, "lateral_errors", errors)
        if not (math.isfinite(self.long_horizon) and self.long_horizon > 2 * math.pi + STEADY_FROM):
            raise ValueError(f"long_horizon must exceed one ellipse period after the transient ({2 * math.pi + STEADY_FROM:.2f} s), got {self.long_horizon!r}")
        if self.mrclam is not None:
            folder = Path(self.mrclam)
            if not (folder / "Landmark_Groundtruth.dat").is_file():
                raise ValueError(f"mrclam must be the folder of a MRCLAM dataset (its Landmark_Groundtruth.dat and RobotN_*.dat; "
                                 f"biotrack data fetch mrclam 6 --to DIR), got {self.mrclam!r}")
            object.__setattr__(self, "mrclam", str(folder))


class MissingResult(Exception):
    """A section asked for a simulation that did not run."""


class Results:
    """The simulation results by key; asking for one that failed raises ``MissingResult``."""

    def __init__(self, outcomes):
        self.outcomes = outcomes

    def outcome(self, key):
        outcome = self.outcomes.get(key)
        if outcome is None:
            raise MissingResult(f"simulation {key!r} was not run")
        if not outcome.ok:
            raise MissingResult(f"simulation {key!r} failed: {outcome.error}")
        return outcome

    def __getitem__(self, key):
        return self.outcome(key).result

    def metrics(self, key):
        """The simulation's ``Metrics`` (computed once, where it ran)."""
        return self.outcome(key).metrics

    def consistency(self, key):
        """The filter's ``Consistency`` of a simulation made with ``consistency=True``."""
        return self.outcome(key).consistency


@dataclass(frozen=True)
class Content:
    """What a section builder returns: its blocks, its verdict (for a claim) and its numbers."""

    blocks: tuple
    verdict: Verdict | None = None
    data: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SectionBuilder:
    key: str
    title: str
    simulations: Callable  # (ReportConfig) -> list[Simulation]
    build: Callable  # (Results, ReportConfig) -> Content

    def section(self, results, config):
        try:
            content = self.build(results, config)
        except MissingResult as exc:
            return Section(self.key, self.title, error=str(exc))
        return Section(self.key, self.title, tuple(content.blocks), content.verdict, content.data)


# ---- formatting ------------------------------------------------------------------------------------


def _g(x, digits=4):
    return f"{x:.{digits}g}"


def _pct(x):
    return f"{100 * x:+.2f}%"


def _ci(s, digits=3):
    lo, hi = s["ci95"]
    return f"{s['mean']:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def _metric(results, key, name):
    return results.metrics(key).per_run[name]


def _first(results, key, name):
    return float(_metric(results, key, name)[0])


# ---- Table 4.1 (Fig. 4.1-4.3) --------------------------------------------------------------------------

LINES = {"line-4": ("4.1", 4), "line-5": ("4.2", 5), "line-6": ("4.3", 6)}
THESIS_TABLE_4_1 = {
    ("line-4", "backstepping"): 1.461,
    ("line-5", "backstepping"): 2.156,
    ("line-6", "backstepping"): 2.971,
    ("line-4", "bioinspired"): 1.287,
    ("line-5", "bioinspired"): 1.425,
    ("line-6", "bioinspired"): 1.563,
}
TABLE_TOLERANCE = 0.01


def _table41_simulations(config):
    sims = []
    for line in LINES:
        sims += controller_pair(line)
        sims.append(Simulation(f"{line}/bioinspired-B2", line, {"controller.type": "bioinspired", "controller.B": 2.0},
                               label="bioinspired, B = 2"))
    return sims


def _table41(results, config):
    rows, cells = [], []
    for line in LINES:
        for c in CONTROLLERS:
            thesis = THESIS_TABLE_4_1[line, c]
            ours = _first(results, f"{line}/{c}", "peak_speed")
            # B is the shunting neuron's bound: backstepping has none, so its B = 2 value is its only value.
            b2 = _first(results, f"{line}/bioinspired-B2", "peak_speed") if c == "bioinspired" else ours
            cells.append({"path": line, "controller": c, "thesis": thesis, "ours": ours,
                          "relative_error": relative_error(ours, thesis), "ours_B2": b2,
                          "relative_error_B2": relative_error(b2, thesis)})
            rows.append((f"y = {LINES[line][1]}", c, f"{thesis:.3f}", f"{ours:.3f}", _pct(relative_error(ours, thesis)),
                         f"{b2:.3f}", _pct(relative_error(b2, thesis))))
    worst_b3 = max(abs(c["relative_error"]) for c in cells)
    worst_b2 = max(abs(c["relative_error_B2"]) for c in cells)
    rule = (f"confirmed when every cell is within {TABLE_TOLERANCE:.0%} with the text's parameters (B = 2); "
            f"confirmed with a correction when every cell is within {TABLE_TOLERANCE:.0%} only with B = 3 "
            "(the value §4.2 uses); not confirmed otherwise")
    if worst_b2 <= TABLE_TOLERANCE:
        verdict = "confirmed"
    elif worst_b3 <= TABLE_TOLERANCE:
        verdict = "confirmed with a correction"
    else:
        verdict = "not confirmed"
    because = (f"with B = 3 every cell is within {100 * worst_b3:.2f}% of the thesis; with the text's B = 2 the "
               f"bioinspired column is off by up to {100 * worst_b2:.1f}%, so the table was made with B = 3")
    blocks = [
        Text("Peak linear speed (the thesis's \"speed overshoot\") on the lines y = 4, 5, 6 from (0, 2.5, 0), no noise, "
             "T = 10 s, dt = 0.01 s, C1 = 1, C2 = 4, C3 = 3, A = 4, D = 2, soft start τ = 0.5 s (the thesis's §4.1). "
             "\"ours\" uses B = 3; the B = 2 columns use the value printed in §4.1. Backstepping has no B."),
        Table(("path", "controller", "thesis (m/s)", "ours, B = 3 (m/s)", "rel. error", "ours, B = 2 (m/s)", "rel. error, B = 2"),
              tuple(rows), "Table 4.1 side by side"),
    ]
    for line, (fig, y) in LINES.items():
        traces = [figures.Trace(c, results[f"{line}/{c}"]) for c in CONTROLLERS]
        blocks.append(Figure(
            f"fig-{fig}",
            f"Fig. {fig}: straight line y = {y} from (0, 2.5, 0), no noise; backstepping and bioinspired overlaid. "
            f"Peak speeds {_ours_of(cells, line, 'backstepping'):.3f} and {_ours_of(cells, line, 'bioinspired'):.3f} m/s.",
            lambda traces=traces, fig=fig, y=y: figures.experiment_figure(
                f"Fig. {fig}: straight path y = {y}, both controllers", traces)))
    return Content(tuple(blocks), Verdict("Table 4.1: peak speed on lines y = 4, 5, 6", verdict, because, rule), {"cells": cells})


def _ours_of(cells, line, controller):
    return next(c["ours"] for c in cells if c["path"] == line and c["controller"] == controller)


# ---- claim 1: peak speed grows linearly with the initial lateral error ------------------------------------------

THESIS_SLOPES = {"backstepping": 0.7, "bioinspired": 0.14}
SLOPE_TOLERANCE = 0.15
LINEAR_R2 = 0.99


def _claim1_simulations(config):
    return list(lateral_sweep(config.lateral_errors).values())


def _claim1(results, config):
    sweep = lateral_sweep(config.lateral_errors)
    errors = np.array(config.lateral_errors)
    peaks = {c: np.array([_first(results, sweep[c, e].key, "peak_speed") for e in config.lateral_errors]) for c in CONTROLLERS}
    fits, rows = {}, []
    for c in CONTROLLERS:
        fit = linear_fit(errors, peaks[c])
        order = np.argsort(errors)
        local = np.diff(peaks[c][order]) / np.diff(errors[order])
        fit.update(thesis_slope=THESIS_SLOPES[c], relative_error=relative_error(fit["slope"], THESIS_SLOPES[c]),
                   local_slope_min=float(local.min()), local_slope_max=float(local.max()))
        fits[c] = fit
        rows.append((c, f"{THESIS_SLOPES[c]:.2f}", f"{fit['slope']:.4f}", _pct(fit["relative_error"]), f"{fit['intercept']:.4f}",
                     f"{fit['r2']:.4f}", f"{fit['local_slope_min']:.3f} to {fit['local_slope_max']:.3f}"))
    slopes_ok = all(abs(f["relative_error"]) <= SLOPE_TOLERANCE for f in fits.values())
    nonlinear = [c for c, f in fits.items() if f["r2"] < LINEAR_R2]
    rule = (f"confirmed when each fitted slope is within {SLOPE_TOLERANCE:.0%} of the thesis's and each fit has "
            f"R² ≥ {LINEAR_R2}; confirmed with a correction when only one of the two holds; not confirmed otherwise")
    slopes_text = ", ".join(f"{c} {f['slope']:.3f}/m (thesis {THESIS_SLOPES[c]}, {_pct(f['relative_error'])})" for c, f in fits.items())
    if slopes_ok and not nonlinear:
        verdict, because = "confirmed", f"slopes {slopes_text}; both fits linear (R² ≥ {LINEAR_R2})"
    elif slopes_ok:
        curves = "; ".join(f"{c} is not linear (R² {fits[c]['r2']:.3f}, local slope {fits[c]['local_slope_min']:.2f} "
                           f"to {fits[c]['local_slope_max']:.2f} per m)" for c in nonlinear)
        verdict, because = "confirmed with a correction", f"average slopes {slopes_text}; but {curves}"
    elif not nonlinear:
        verdict, because = "confirmed with a correction", f"linear (R² ≥ {LINEAR_R2}), but the slopes are {slopes_text}"
    else:
        verdict, because = "not confirmed", f"slopes {slopes_text}; not linear: {', '.join(nonlinear)}"
    thesis_points = {c: ([1.5, 2.5, 3.5], [THESIS_TABLE_4_1[f"line-{y}", c] for y in (4, 5, 6)]) for c in CONTROLLERS}
    sweep_rows = tuple((f"{e:.2f}", *(f"{peaks[c][i]:.4f}" for c in CONTROLLERS)) for i, e in enumerate(config.lateral_errors))
    blocks = (
        Text(f"The line y = 2.5 + e from (0, 2.5, 0) for each initial lateral error e = {min(errors):g} .. {max(errors):g} m "
             f"({len(errors)} values), both controllers, noise-free, Table 4.1's gains (B = 3). The thesis reads its three "
             "table cells as: +0.7 m/s of peak speed per metre of initial error for backstepping, +0.14 for bioinspired. "
             "The local slope is the slope between neighbouring sweep points."),
        Table(("controller", "thesis slope", "fitted slope", "rel. error", "intercept (m/s)", "R²", "local slope (per m)"),
              tuple(rows), "Claim 1: linear fits of peak speed against the initial lateral error"),
        Figure("fig-claim1", "Claim 1: peak linear speed against the initial lateral error, fitted lines, and the thesis's "
               "Table 4.1 cells (crosses).",
               lambda: figures.sweep_figure("Claim 1: peak speed vs initial lateral error",
                                            {c: (errors, peaks[c]) for c in CONTROLLERS}, fits, thesis_points)),
        Table(("initial lateral error (m)", *(f"{c} peak speed (m/s)" for c in CONTROLLERS)), sweep_rows, "The sweep"),
    )
    data = {"fits": fits, "sweep": [{"lateral_error": float(e), **{c: float(peaks[c][i]) for c in CONTROLLERS}}
                                    for i, e in enumerate(config.lateral_errors)]}
    return Content(blocks, Verdict("Claim 1: peak speed grows linearly with the initial lateral error (+0.7 / +0.14 per m)",
                                   verdict, because, rule), data)


# ---- claim 2: speed jump at the start on circles -------------------------------------------------------------------

CIRCLES = {
    "circle-1": ("4.7", "circle x² + y² = 1 from (0, −0.8, 0)"),
    "circle-1.5": ("4.8", "circle x² + y² = 2.25 from (0, −0.8, 0)"),
    "circle-start": ("4.9", "circle x² + y² = 1 from (−0.5, 1, 0)"),
}
JUMP_TOLERANCE = 0.01
NEAR_ZERO = 0.1


def _claim2_simulations(config):
    return [s for name in CIRCLES for s in controller_pair(name)]


def _claim2(results, config):
    rows, data, blocks = [], [], []
    for name, (fig, what) in CIRCLES.items():
        sims = {s.label: s for s in controller_pair(name)}
        sc = sims["bioinspired"].build()
        e_x0 = initial_along_track_error(sc)
        jump = sims["backstepping"].build().controller.C1 * e_x0  # (3.1) with v_d(0) = 0 under the soft start
        first_step = sc.dt * sc.controller.B * max(e_x0, 0.0)  # (3.10) from v_s = 0, with f(e_X) = max(e_X, 0)
        r = {c: results[sims[c].key] for c in CONTROLLERS}
        row = {"experiment": name, "e_X0": e_x0, "C1_e_X0": jump, "shunting_first_step": first_step}
        for c in CONTROLLERS:
            row[f"{c}_first_speed"] = _first(results, sims[c].key, "initial_speed_jump")
            row[f"{c}_peak_accel"] = _first(results, sims[c].key, "peak_accel")
        data.append(row)
        rows.append((name, f"{e_x0:.3f}", f"{jump:.3f}", f"{row['backstepping_first_speed']:.4f}",
                     f"{row['bioinspired_first_speed']:.4f}", f"{row['backstepping_peak_accel']:.2f}",
                     f"{row['bioinspired_peak_accel']:.2f}"))
        traces = [figures.Trace(c, r[c]) for c in CONTROLLERS]
        blocks.append(Figure(
            f"fig-{fig}", f"Fig. {fig}: {what}, no noise; backstepping and bioinspired overlaid. First-step speeds "
            f"{row['backstepping_first_speed']:.3f} and {row['bioinspired_first_speed']:.3f} m/s.",
            lambda traces=traces, fig=fig, what=what: figures.experiment_figure(
                f"Fig. {fig}: {what}, both controllers", traces, equal_aspect=True)))
    jumps_ok = all(abs(d["backstepping_first_speed"] - d["C1_e_X0"]) <= JUMP_TOLERANCE * abs(d["C1_e_X0"]) for d in data)
    smooth_ok = all(d["bioinspired_first_speed"] <= NEAR_ZERO * d["backstepping_first_speed"] for d in data)
    rule = (f"confirmed when on every circle backstepping's first-step speed is C1·e_X(0) within {JUMP_TOLERANCE:.0%} and "
            f"the bioinspired one is below {NEAR_ZERO:.0%} of it; confirmed with a correction when one of the two holds; "
            "not confirmed otherwise")
    verdict = {2: "confirmed", 1: "confirmed with a correction", 0: "not confirmed"}[jumps_ok + smooth_ok]
    because = "; ".join(f"{d['experiment']}: v(0) {d['backstepping_first_speed']:.3f} vs {d['bioinspired_first_speed']:.3f} m/s, "
                        f"peak |dv/dt| {d['backstepping_peak_accel']:.0f} vs {d['bioinspired_peak_accel']:.1f} m/s²" for d in data)
    intro = Text("The three noise-free circle experiments, both controllers (C1 = 1, C2 = 2, C3 = 4, A = 4, B = 3, D = 2). "
                 "The robot starts at rest, so the first command is a speed jump; peak |dv/dt| includes that step "
                 f"(over dt = {results['circle-1/backstepping'].dt:g} s). With the soft start v_d(0) = 0, so backstepping's first "
                 "command is exactly C1·e_X(0) (3.1), and the shunting neuron's first output is dt·B·e_X(0) (3.10): "
                 + ", ".join(f"{d['shunting_first_step']:.3f}" for d in data) + " m/s here.")
    table = Table(("experiment", "e_X(0) (m)", "C1·e_X(0) (m/s)", "backstepping v(0) (m/s)", "bioinspired v(0) (m/s)",
                   "backstepping peak |dv/dt| (m/s²)", "bioinspired peak |dv/dt| (m/s²)"), tuple(rows),
                  "Claim 2: speed at the first step and peak |dv/dt|")
    return Content((intro, table, *blocks), Verdict("Claim 2: on circles backstepping jumps to C1·e_X(0) at t = 0, the "
                                                    "bioinspired controller starts near 0", verdict, because, rule), {"circles": data})


# ---- claim 3: the UKF's estimates against raw measurements -----------------------------------------------------------

NOISE_SETTINGS = (
    ("line-noise", 1e-4, "4.4", "line y = 4"),
    ("line-noise", 2e-4, "4.5", "line y = 4"),
    ("line-noise", 1e-3, "4.6", "line y = 4"),
    ("circle-noise", 1e-4, "4.10", "circle x² + y² = 1"),
    ("circle-noise", 2e-4, "4.11", "circle x² + y² = 1"),
)
MUCH_BETTER = 0.5
ZOOMS = {
    "line-noise": figures.Zoom(t=7.0, dx=0.35, dy=0.07),
    "circle-noise": figures.Zoom(t=7.0, dx=0.12, dy=0.12),
    "high-noise": figures.Zoom(t=7.0, dx=0.35, dy=0.12),
    "ellipse": figures.Zoom(t=7.0, dx=0.12, dy=0.12),
}


LOW_NOISE = ("line-noise", 1e-4)
"""Claim 4's low-noise reference (a claim 3 setting): the one whose UKF consistency is also tested."""


def _noise_sims(scenario, R):
    return noise_pair(scenario, R, consistency=(scenario, R) == LOW_NOISE)


def command_roughness(result):
    """Steady-state RMS of dv/dt and dω/dt over t >= STEADY_FROM, per run: the ripple noise puts on the commands."""
    return (steady_state(result, np.diff(result.v, axis=1) / result.dt),
            steady_state(result, np.diff(result.w, axis=1) / result.dt))


def _noise_numbers(results, sims):
    """Per-run numbers of one noise setting (``sims``: its "none" and "ukf" simulations): estimate vs raw
    measurement (the UKF loop), commands and tracking (both loops, paired run by run by the shared noise draws)."""
    raw, ukf = results[sims["none"].key], results[sims["ukf"].key]
    m = results.metrics(sims["ukf"].key).per_run
    (dv_raw, dw_raw), (dv_ukf, dw_ukf) = command_roughness(raw), command_roughness(ukf)
    per_run = {
        "measurement_rmse": m["measurement_rmse"],
        "estimation_rmse": m["estimation_rmse"],
        "position_ratio": m["estimation_rmse"] / m["measurement_rmse"],
        "measurement_heading_rmse": m["measurement_heading_rmse"],
        "estimation_heading_rmse": m["estimation_heading_rmse"],
        "heading_ratio": m["estimation_heading_rmse"] / m["measurement_heading_rmse"],
        "dv_roughness_raw": dv_raw, "dv_roughness_ukf": dv_ukf, "dv_roughness_ratio": dv_ukf / dv_raw,
        "dw_roughness_raw": dw_raw, "dw_roughness_ukf": dw_ukf, "dw_roughness_ratio": dw_ukf / dw_raw,
        "tracking_raw": steady_state(raw, position_error(raw)),
        "tracking_ukf": steady_state(ukf, position_error(ukf)),
    }
    return {k: summarise(v) for k, v in per_run.items()}


def _noise_figure(title, pair, scenario):
    traces = [figures.Trace("without filter", pair["none"]), figures.Trace("with UKF", pair["ukf"], measurement=True, estimate=True)]
    return lambda: figures.experiment_figure(title, traces, equal_aspect=scenario == "circle-noise", zoom=ZOOMS[scenario])


def _claim3_simulations(config):
    return [s for scenario, R, *_ in NOISE_SETTINGS for s in _noise_sims(scenario, R).values()]


def _claim3(results, config):
    settings, est_rows, loop_rows, figs = [], [], [], []
    for scenario, R, fig, path in NOISE_SETTINGS:
        sims = _noise_sims(scenario, R)
        pair = {loop: results[s.key] for loop, s in sims.items()}
        n = _noise_numbers(results, sims)
        settings.append({"scenario": scenario, "R": R, "Q": 1e-6, "figure": fig, "runs": pair["ukf"].runs, **n})
        label = f"{path}, R = {sci(R)}"
        est_rows.append((label, _ci(n["measurement_rmse"]), _ci(n["estimation_rmse"]), _ci(n["position_ratio"]),
                         _ci(n["measurement_heading_rmse"]), _ci(n["estimation_heading_rmse"]), _ci(n["heading_ratio"])))
        loop_rows.append((label, _ci(n["dv_roughness_raw"]), _ci(n["dv_roughness_ukf"]), _ci(n["dv_roughness_ratio"]),
                          _ci(n["dw_roughness_raw"]), _ci(n["dw_roughness_ukf"]), _ci(n["dw_roughness_ratio"]),
                          _ci(n["tracking_raw"]), _ci(n["tracking_ukf"])))
        figs.append(Figure(
            f"fig-{fig}", f"Fig. {fig}: {path}, Q = 1e-6, R = {sci(R)}, bioinspired controller, run 0 of {pair['ukf'].runs}: the loop "
            "without a filter (the controller sees raw measurements, the wide line) and the loop with the UKF drawn on it. The "
            "close-up adds the UKF loop's measurements (grey dots) and its estimate (dotted); (d) shows each loop's distance to "
            "the reference, (e) the UKF's estimate against the raw measurement, both against the true position (the same R on "
            "another path gives the same picture: the measurement's errors are the same draws, run i of every setting sharing "
            "them, and the estimate's error hardly depends on the path). "
            f"Estimate/measurement RMSE ratio {n['position_ratio']['mean']:.3f} over the runs.",
            _noise_figure(f"Fig. {fig}: {path}, Q = 1e-6, R = {sci(R)}, without filter and with UKF", pair, scenario)))
    upper = lambda s: s["ci95"][1]  # noqa: E731
    estimates_better = all(upper(s["position_ratio"]) < 1 and upper(s["heading_ratio"]) < 1 for s in settings)
    much_better = all(upper(s["position_ratio"]) < MUCH_BETTER and upper(s["heading_ratio"]) < MUCH_BETTER for s in settings)
    smoother = all(upper(s["dv_roughness_ratio"]) < 1 and upper(s["dw_roughness_ratio"]) < 1 for s in settings)
    rule = (f"confirmed when in every setting the 95% upper bounds of the estimate/measurement RMSE ratios (position and "
            f"heading) are below {MUCH_BETTER} and those of the roughness ratios (dv/dt and dω/dt, UKF loop / raw loop) "
            "below 1; confirmed with a correction when the estimates are better (ratios below 1) but not by that much, or "
            "the commands are not smoother; not confirmed when some estimate ratio reaches 1")
    if much_better and smoother:
        verdict = "confirmed"
    elif estimates_better:
        verdict = "confirmed with a correction"
    else:
        verdict = "not confirmed"
    because = ("position RMSE ratio " + ", ".join(f"{s['position_ratio']['mean']:.2f}" for s in settings)
               + "; dv/dt roughness ratio " + ", ".join(f"{s['dv_roughness_ratio']['mean']:.2f}" for s in settings)
               + " (settings in table order)")
    if not smoother:
        because += "; the commands are not smoother in every setting"
    track = ", ".join(f"{s['tracking_raw']['mean'] * 1000:.1f} → {s['tracking_ukf']['mean'] * 1000:.1f}" for s in settings)
    blocks = (
        Text(f"For each noise setting of the thesis (Q = 1e-6; line R = 1e-4, 2e-4, 1e-3; circle R = 1e-4, 2e-4; variances), "
             f"{config.runs} Monte Carlo runs of the bioinspired controller, once without a filter (the controller sees the "
             "raw measurement) and once with the UKF in the loop (Julier points, κ = 1, the filter's Q and R matched to the "
             "noise). Run i of both loops draws the same noise, so ratios are taken run by run. Cells are the mean and the 95% "
             "interval of the mean over the runs. Position RMSE is over x and y, heading RMSE over θ, both against the true "
             f"pose over the whole run. Command roughness is the RMS of dv/dt (or dω/dt) over the steady state t ≥ {STEADY_FROM:g} s."),
        Table(("setting", "raw position RMSE (m)", "UKF position RMSE (m)", "ratio", "raw heading RMSE (rad)",
               "UKF heading RMSE (rad)", "ratio"), tuple(est_rows), "Claim 3: estimate against raw measurement (UKF loop)"),
        Table(("setting", "dv/dt RMS, raw loop (m/s²)", "dv/dt RMS, UKF loop (m/s²)", "ratio", "dω/dt RMS, raw loop (rad/s²)",
               "dω/dt RMS, UKF loop (rad/s²)", "ratio", f"tracking error t ≥ {STEADY_FROM:g} s, raw loop (m)",
               "tracking error, UKF loop (m)"), tuple(loop_rows), "Claim 3: commands and tracking, both loops"),
        Text(f"Not claimed by the thesis but measured: the steady-state RMS tracking error of the true robot (mm, raw loop → UKF "
             f"loop) is {track}. The process noise Q moves the robot itself, and no filter removes that."),
        *figs,
    )
    return Content(blocks, Verdict("Claim 3: with noise the UKF gives much better pose estimates than raw measurements "
                                   "and smoother commands", verdict, because, rule), {"settings": settings})


# ---- claim 4: the UKF "fails" at Q = R = 1e-4 -------------------------------------------------------------------

NEES_LIMIT = 2.0  # mean NEES above twice its ideal value (the state dimension, 3) marks an inconsistent filter
DEGRADED = 3.0


def _high_noise_pair():
    return {
        "none": Simulation("high-noise/none", "high-noise", {"filter.type": "none"}, monte_carlo=True, label="without filter"),
        "ukf": Simulation("high-noise/ukf", "high-noise", {}, monte_carlo=True, label="with UKF", consistency=True),
    }


def _claim4_simulations(config):
    return [*_noise_sims(*LOW_NOISE).values(), *_high_noise_pair().values()]


def _filter_numbers(results, sims):
    """The noise setting's numbers plus the UKF's consistency (NEES and NIS against chi-square, ``SimResult.consistency``)."""
    n = _noise_numbers(results, sims)
    c = results.consistency(sims["ukf"].key)
    n.update(
        nees=summarise(c.nees.per_run),
        nees_in_band=c.nees.fraction_inside,
        nees_band=[float(np.nanmin(c.nees.lower)), float(np.nanmax(c.nees.upper))],
        nis=summarise(c.nis.per_run),
        nis_in_band=c.nis.fraction_inside,
        final_error_raw=summarise(_metric(results, sims["none"].key, "final_error")),
        final_error_ukf=summarise(_metric(results, sims["ukf"].key, "final_error")),
    )
    return n


def _claim4(results, config):
    low = _filter_numbers(results, _noise_sims(*LOW_NOISE))
    high_sims = _high_noise_pair()
    pair = {loop: results[s.key] for loop, s in high_sims.items()}
    high = _filter_numbers(results, high_sims)
    rows = []
    for label, n in (("Q = 1e-6, R = 1e-4", low), ("Q = R = 1e-4", high)):
        rows.append((label, _ci(n["measurement_rmse"]), _ci(n["estimation_rmse"]), _ci(n["position_ratio"]), _ci(n["nees"]),
                     f"{100 * n['nees_in_band']:.0f}%", _ci(n["nis"]), f"{100 * n['nis_in_band']:.0f}%",
                     _ci(n["tracking_raw"]), _ci(n["tracking_ukf"]), _ci(n["final_error_ukf"])))
    fails = (high["position_ratio"]["ci95"][1] >= 1 or high["nees"]["mean"] > NEES_LIMIT * 3
             or high["nis"]["mean"] > NEES_LIMIT * 3)
    degradation = high["tracking_ukf"]["mean"] / low["tracking_ukf"]["mean"]
    filter_effect = high["tracking_ukf"]["mean"] / high["tracking_raw"]["mean"]
    rule = (f"the UKF fails when its position estimate is no better than the raw measurement (95% upper bound of the "
            f"ratio ≥ 1) or it is inconsistent (mean NEES or NIS > {NEES_LIMIT:g} × 3, their degrees of freedom); confirmed when it "
            f"fails; confirmed with a correction when it does not fail but the steady-state tracking error grows at least "
            f"{DEGRADED:g}× against Q = 1e-6; not confirmed otherwise")
    if fails:
        verdict = "confirmed"
    elif degradation >= DEGRADED:
        verdict = "confirmed with a correction"
    else:
        verdict = "not confirmed"
    if abs(filter_effect - 1) <= 0.2:
        without = (f"the loop without a filter tracks about as well ({high['tracking_raw']['mean'] * 1000:.1f} mm): the loss "
                   "comes from the process noise moving the robot, which no filter can undo")
    else:
        without = f"the loop without a filter tracks to {high['tracking_raw']['mean'] * 1000:.1f} mm"
    because = (f"tracking error {low['tracking_ukf']['mean'] * 1000:.1f} → {high['tracking_ukf']['mean'] * 1000:.1f} mm "
               f"({degradation:.1f}×), but the UKF {'fails' if fails else 'does not fail'}: estimate/measurement RMSE ratio "
               f"{high['position_ratio']['mean']:.2f}, mean NEES {high['nees']['mean']:.2f} and NIS {high['nis']['mean']:.2f} "
               f"(ideal 3); {without}")
    blocks = (
        Text("Fig. 5.1: the line y = 4 with process and measurement noise of variance 1e-4 each (Q = R = 1e-4), bioinspired "
             f"controller, {config.runs} Monte Carlo runs with the UKF and without a filter, against the lower process noise of "
             "claim 3 (Q = 1e-6, R = 1e-4). The thesis says the path \"tends to become unstable\" and the UKF \"is eventually "
             "going to fail\". Measured, \"fails\" would show as an estimate no better than the raw measurement, or as an "
             "inconsistent filter: its normalised estimation error squared (NEES, e^T P^-1 e over x, y, θ) or normalised "
             "innovation squared (NIS, y^T S^-1 y of the measurement's innovation) far above 3, the value of a filter whose "
             "errors match its covariance. 'In band' is the share of steps at which the statistic averaged over the runs lies "
             f"in its 95% χ² interval ({high['nees_band'][0]:.2f} to {high['nees_band'][1]:.2f}); about 95% for a consistent "
             "filter. The NIS needs no knowledge of the truth: it is what a filter on a real robot can check."),
        Table(("setting", "raw position RMSE (m)", "UKF position RMSE (m)", "ratio", "mean NEES", "NEES in band", "mean NIS", "NIS in band",
               f"tracking error t ≥ {STEADY_FROM:g} s, raw loop (m)", "tracking error, UKF loop (m)", "final error, UKF loop (m)"),
              tuple(rows), "Claim 4: the UKF at low and at high process noise"),
        Figure("fig-5.1", "Fig. 5.1: line y = 4 with Q = R = 1e-4, bioinspired controller, run 0: without a filter and with "
               "the UKF drawn on it; the close-up adds the UKF loop's measurements (grey dots) and its estimate (dotted); (d) each "
               "loop's distance to the reference, (e) the estimate's error against the measurement's.",
               _noise_figure("Fig. 5.1: straight path y = 4, Q = R = 1e-4, without filter and with UKF", pair, "high-noise")),
    )
    data = {"low_noise": low, "high_noise": high, "tracking_degradation": degradation, "filter_fails": bool(fails)}
    return Content(blocks, Verdict("Claim 4: at Q = R = 1e-4 the UKF fails", verdict, because, rule), data)


# ---- claim 5: the ellipse ---------------------------------------------------------------------------------------

TRACKED = 0.01  # a steady-state error below 1% of the ellipse's smaller semi-axis counts as tracking it
ELLIPSE_UKF = {"filter.type": "ukf", "noise.Q": 1e-6, "noise.R": 1e-4}


def _long_runs(config):
    T = config.long_horizon
    return {
        "ellipse, backstepping": Simulation("ellipse-long/backstepping", "ellipse", {"T": T, "controller.type": "backstepping"},
                                            label="ellipse, backstepping"),
        "ellipse, bioinspired": Simulation("ellipse-long/bioinspired", "ellipse", {"T": T, "controller.type": "bioinspired"},
                                           label="ellipse, bioinspired"),
        "ellipse, bioinspired, dt = 0.001 s": Simulation("ellipse-long-dt0.001/bioinspired", "ellipse",
                                                         {"T": T, "dt": 0.001, "controller.type": "bioinspired"},
                                                         label="ellipse, bioinspired, dt = 0.001 s"),
        "circle x² + y² = 1, bioinspired": Simulation("circle-1-long/bioinspired", "circle-1", {"T": T, "controller.type": "bioinspired"},
                                                      label="circle x² + y² = 1, bioinspired"),
    }


def _claim5_simulations(config):
    return [*controller_pair("ellipse"), *controller_pair("ellipse", ELLIPSE_UKF, suffix="-ukf"), *_long_runs(config).values()]


def _last_period_max(sim, result):
    """Max position error over the last full period of the reference (t >= T - 2π/rate)."""
    sc = sim.build()
    since = sc.T - 2 * math.pi / sc.reference.rate
    return float(position_error(result)[0, result.time >= since].max())


def _claim5(results, config):
    short = {c: results[f"ellipse/{c}"] for c in CONTROLLERS}
    noisy = {c: results[f"ellipse-ukf/{c}"] for c in CONTROLLERS}
    long = {label: (sim, results[sim.key]) for label, sim in _long_runs(config).items()}
    minor = min(controller_pair("ellipse")[0].build().reference.semi_axes)
    rows, data = [], {"short": {}, "long": {}}
    for c, r in short.items():
        pe = position_error(r)
        d = {"steady_rms": float(steady_state(r, pe)[0]), "steady_max": float(steady_state(r, pe, "max")[0]),
             "final": float(pe[0, -1])}
        data["short"][c] = d
        rows.append((f"ellipse, {c}, T = 10 s", f"{d['steady_rms'] * 1000:.2f}", f"{d['steady_max'] * 1000:.2f}", "–"))
    for label, (sim, r) in long.items():
        data["long"][label] = {"last_period_max": _last_period_max(sim, r), "dt": r.dt, "T": float(r.time[-1])}
        rows.append((f"{label}, T = {r.time[-1]:g} s", "–", "–", f"{data['long'][label]['last_period_max'] * 1000:.3f}"))
    bio = data["long"]["ellipse, bioinspired"]["last_period_max"]
    fine = data["long"]["ellipse, bioinspired, dt = 0.001 s"]["last_period_max"]
    circle = data["long"]["circle x² + y² = 1, bioinspired"]["last_period_max"]
    data.update(minor_semi_axis=minor, threshold=TRACKED * minor, dt_scaling=fine / bio)
    rule = (f"the thesis's claim (the controller cannot track the ellipse accurately) is not confirmed when the bioinspired "
            f"controller's steady-state error (max over the last period of a {config.long_horizon:g} s run) is below "
            f"{TRACKED:.0%} of the smaller semi-axis ({TRACKED * minor * 1000:.1f} mm); confirmed otherwise")
    verdict = "not confirmed" if bio < TRACKED * minor else "confirmed"
    because = (f"steady-state error {bio * 1000:.2f} mm ({100 * bio / minor:.2f}% of the semi-axis), the same order as the "
               f"circle's {circle * 1000:.2f} mm, and {fine / bio:.2f}× that at dt = 0.001 s: a first-order Euler "
               "discretisation error, not a failure to track")
    traces = [figures.Trace(c, short[c]) for c in CONTROLLERS]
    noisy_traces = [figures.Trace("backstepping", noisy["backstepping"], estimate=True),
                    figures.Trace("bioinspired", noisy["bioinspired"], measurement=True, estimate=True)]
    styles = {"ellipse, bioinspired, dt = 0.001 s": "--", "circle x² + y² = 1, bioinspired": ":"}
    long_traces = [figures.Trace(label, r, style=styles.get(label, "-")) for label, (sim, r) in long.items()]
    blocks = (
        Text("The ellipse x² + 1.5 y² = 2.25 (x = 1.5 cos t, y = √1.5 sin t) from (0, −0.8, 0), circle gains, with the exact "
             "feed-forward v_d (2.57) and ω_d (2.58), which vary along the ellipse. The thesis says the controller tracks it "
             "only inaccurately because v_d and ω_d are not constant. Fig. 4.12 is the noise-free run with both controllers; "
             "Fig. 4.13 the same with the UKF in the loop (Q = 1e-6, R = 1e-4), as §4.3's first sentence describes; Fig. 4.14 "
             f"the tracking errors over time. Steady state is t ≥ {STEADY_FROM:g} s of the 10 s run, and the last full period "
             f"(2π s) of {config.long_horizon:g} s runs, where the start is long forgotten."),
        Table(("run", f"RMS error, t ≥ {STEADY_FROM:g} s (mm)", f"max error, t ≥ {STEADY_FROM:g} s (mm)",
               "max error, last period (mm)"), tuple(rows), "Claim 5: position error on the ellipse"),
        Figure("fig-4.12", "Fig. 4.12: ellipse x² + 1.5 y² = 2.25 from (0, −0.8, 0), no noise; both controllers overlaid.",
               lambda: figures.experiment_figure("Fig. 4.12: elliptical path x² + 1.5y² = 2.25, both controllers", traces,
                                                 equal_aspect=True)),
        Figure("fig-4.13", "Fig. 4.13: the same ellipse with the UKF in the loop, Q = 1e-6, R = 1e-4 (one run), both controllers; "
               "the close-up adds the bioinspired loop's measurements (grey dots) and each loop's estimate (dotted, in a "
               "darker shade of its colour); (d) each loop's distance to the reference, (e) each estimate's error.",
               lambda: figures.experiment_figure("Fig. 4.13: elliptical path with UKF, Q = 1e-6, R = 1e-4, both controllers",
                                                 noisy_traces, equal_aspect=True,
                                                 zoom=ZOOMS["ellipse"])),
        Figure("fig-4.14", "Fig. 4.14: tracking errors on the ellipse (no noise), as the thesis shows them: (a) the linear "
               "velocity error v − v_d, (b) the angular velocity error ω − ω_d, against the feed-forward of (2.57)-(2.58). "
               "The position error is in the next figure.",
               lambda: figures.tracking_error_figure("Fig. 4.14: tracking errors on the elliptical path", traces)),
        Figure("fig-claim5", f"Claim 5: position error over {config.long_horizon:g} s runs: the ellipse with both controllers, with "
               "a ten times smaller step, and the unit circle for comparison.",
               lambda: figures.error_decay_figure("Claim 5: the error settles at a floor set by dt", long_traces, position_error)),
    )
    return Content(blocks, Verdict("Claim 5: the controller cannot track the ellipse accurately (v_d, ω_d vary)",
                                   verdict, because, rule), data)


SECTIONS = [
    SectionBuilder("table-4.1", "Table 4.1: speed overshoot on straight lines", _table41_simulations, _table41),
    SectionBuilder("claim-1", "Claim 1: peak speed against initial lateral error", _claim1_simulations, _claim1),
    SectionBuilder("claim-2", "Claim 2: the speed jump at the start (circles)", _claim2_simulations, _claim2),
    SectionBuilder("claim-3", "Claim 3: the UKF against raw measurements", _claim3_simulations, _claim3),
    SectionBuilder("claim-4", "Claim 4: does the UKF fail at Q = R = 1e-4?", _claim4_simulations, _claim4),
    SectionBuilder("claim-5", "Claim 5: tracking the ellipse", _claim5_simulations, _claim5),
]
"""The report's sections in order. Each lists its simulations and builds its part from their results."""
