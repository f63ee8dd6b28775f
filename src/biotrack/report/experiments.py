"""The experiments of the thesis (its Chapter 4 and Fig. 5.1) as simulations to run, and the numbers computed from them.

A ``Simulation`` names one call of ``biotrack.simulate``: a shipped scenario, dotted overrides and whether
it is a Monte Carlo experiment (``runs`` runs) or a deterministic one (a single run). Simulations are keyed,
so two report sections that need the same experiment share one run. Runs of one seed share their noise
draws whatever the filter or controller (run i draws from ``SeedSequence(seed, spawn_key=(i,))``), so the
"without filter" and "with UKF" variants of a noise setting are paired run by run.

Nothing here imports matplotlib: figures live in ``figures.py``.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis.metrics import Metrics
from ..robot import tracking_error
from ..runtime import interrupts
from ..scenario import load_scenario
from ..sim.simulation import simulate

CONTROLLERS = ("backstepping", "bioinspired")
STEADY_FROM = 5.0
"""Steady state: the second half of the 10 s horizon, t >= 5 s (the transients of every experiment are over)."""


@dataclass(frozen=True)
class Simulation:
    """One ``simulate`` call: a shipped scenario with dotted overrides; ``label`` names it in legends."""

    key: str
    scenario: str
    overrides: dict = field(default_factory=dict)
    monte_carlo: bool = False
    label: str = ""
    consistency: bool = False  # also test the filter's NEES/NIS (SimResult.consistency), where it runs
    max_runs: int = 0  # a Monte Carlo experiment's most runs (0: the report's runs); long horizons keep the report bounded

    def build(self):
        return load_scenario(self.scenario, self.overrides or None)

    def runs(self, monte_carlo_runs):
        if not self.monte_carlo:
            return 1
        return min(monte_carlo_runs, self.max_runs) if self.max_runs else monte_carlo_runs


@dataclass(frozen=True)
class Outcome:
    """What running a ``Simulation`` gave: the result with its metrics (and consistency, when asked), or the
    error that stopped it; and the time taken (s)."""

    simulation: Simulation
    result: object = None
    metrics: object = None
    consistency: object = None
    error: str = ""
    seconds: float = 0.0

    @property
    def ok(self):
        return self.result is not None


def run_simulation(simulation, runs, seed):
    """Run one simulation; a failure becomes an ``Outcome`` with its error instead of an exception."""
    start = time.perf_counter()
    try:
        result = simulate(simulation.build(), runs=simulation.runs(runs), seed=seed)
        consistency = result.consistency() if simulation.consistency else None
        return Outcome(simulation, result=result, metrics=result.metrics(), consistency=consistency,
                       seconds=time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - one failed experiment must not stop the others
        interrupts.check()  # ... but an interrupt is never recorded as a failure
        return Outcome(simulation, error=f"{type(exc).__name__}: {exc}", seconds=time.perf_counter() - start)


def _first_of_each(simulations):
    unique = {}
    for sim in simulations:
        unique.setdefault(sim.key, sim)
    return list(unique.values())


def run_simulations(simulations, runs, seed, on_start=None, on_done=None, workers=1):
    """Run each simulation once (by key); returns ``{key: Outcome}`` in the order given.

    ``workers`` > 1 spreads the simulations over that many processes; the numbers do not change, since
    every simulation draws from its own seed. ``on_start(simulation)`` (one process only) and
    ``on_done(outcome)`` report progress.
    """
    unique = _first_of_each(simulations)
    outcomes = {}
    if workers <= 1:
        for sim in unique:
            interrupts.check()
            if on_start:
                on_start(sim)
            outcomes[sim.key] = run_simulation(sim, runs, seed)
            if on_done:
                on_done(outcomes[sim.key])
        return outcomes

    def collect(index, future):
        try:
            outcome = future.result()
        except Exception as exc:  # noqa: BLE001 - a worker that died takes only its simulation down
            outcome = Outcome(unique[index], error=f"{type(exc).__name__}: {exc}")
        outcomes[outcome.simulation.key] = outcome
        if on_done:
            on_done(outcome)

    interrupts.run_in_processes(run_simulation, [(sim, runs, seed) for sim in unique], workers, collect)
    return {sim.key: outcomes[sim.key] for sim in unique}


# ---- the experiments of the thesis (Chapter 4, Fig. 5.1) ---------------------------------------------


def controller_pair(scenario, overrides=None, monte_carlo=False, suffix=""):
    """The scenario once per controller (the thesis's comparison figures)."""
    overrides = dict(overrides or {})
    return [
        Simulation(
            key=f"{scenario}{suffix}/{c}",
            scenario=scenario,
            overrides={**overrides, "controller.type": c},
            monte_carlo=monte_carlo,
            label=c,
        )
        for c in CONTROLLERS
    ]


def sci(x):
    """A noise variance as the thesis writes it: 1e-4, 2e-4, 1e-3."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def noise_pair(scenario, R, Q=None, consistency=False):
    """A noise setting run without a filter (the controller sees raw measurements) and with the UKF."""
    overrides = {"noise.R": R} if Q is None else {"noise.R": R, "noise.Q": Q}
    tag = f"R={sci(R)}" if Q is None else f"Q={sci(Q)},R={sci(R)}"
    return {
        loop: Simulation(
            key=f"{scenario}/{tag}/{loop}",
            scenario=scenario,
            overrides={**overrides, "filter.type": loop},
            monte_carlo=True,
            label="without filter" if loop == "none" else "with UKF",
            consistency=consistency and loop == "ukf",
        )
        for loop in ("none", "ukf")
    }


def lateral_sweep(errors):
    """Claim 1: line y = 2.5 + e from (0, 2.5, 0) for each initial lateral error e, per controller."""
    return {
        (c, float(e)): Simulation(
            key=f"sweep/{c}/e={e:.4g}",
            scenario="line-4",
            overrides={"reference.start": [0.0, 2.5 + float(e)], "controller.type": c},
            label=c,
        )
        for c in CONTROLLERS
        for e in errors
    }


# ---- numbers from results ------------------------------------------------------------------------------


def steady_state(result, values, reduce="rms"):
    """Per-run RMS (or max) of a time series (runs, n) over t >= STEADY_FROM."""
    window = values[:, result.time[: values.shape[1]] >= STEADY_FROM]
    if reduce == "max":
        return np.abs(window).max(axis=1)
    return np.sqrt(np.mean(window**2, axis=1))


def initial_along_track_error(scenario):
    """e_X(0): the body-frame driving-direction error of the start pose against P_d(0) (2.55)."""
    ref = scenario.reference.sample(np.zeros(1))
    return float(tracking_error(ref.pose[0], np.asarray(scenario.start))[0])


def summarise(values):
    """Mean, std and the 95% interval of the mean of per-run values (as ``Metrics.summary`` gives them)."""
    return Metrics({"value": np.asarray(values, dtype=float)}).summary()["value"]


def linear_fit(x, y):
    """Least-squares line y = slope x + intercept, with its coefficient of determination R^2."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    r2 = 1.0 - float(np.sum(resid**2)) / float(np.sum((y - y.mean()) ** 2))
    return {"slope": float(slope), "intercept": float(intercept), "r2": r2}


def relative_error(ours, thesis):
    return (ours - thesis) / thesis
