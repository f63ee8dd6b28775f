"""The record a simulation returns: every signal of every run and step, with save/load and a dataframe."""

import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

_SIGNAL = "signal:"  # the prefix of a plant signal's array in a saved result
_FORMAT = "biotrack-result-1"


@dataclass(frozen=True)
class SimResult:
    """Histories of a batch of runs; ``runs`` is the batch, ``steps`` the number of control steps.

    Poses have shape (runs, steps + 1, 3) at the times ``time`` (steps + 1,); commands, wheel speeds
    and the shunting state v_s have one entry per control step (runs, steps[, 2]). ``v_s`` is None
    for a controller without a shunting neuron. ``covariance`` is the filter's P, (runs, steps + 1, 3, 3).
``measurement_status`` (runs, steps + 1), int8, holds the ``StepStatus`` flags of each filter step
(what was done with that measurement: used, partial, missing, rejected, plus repaired); the first
measurement, which starts the filter, is "used". ``injected_faults`` (runs, steps + 1), int8, holds
the flags of the sensor faults injected into each measurement (``biotrack.faults``: OUTLIER,
DROPOUT, STUCK, BIAS), or is None when the scenario injects none. ``plant_signals`` holds the
plant's extra signals per control step, {name: (runs, steps)} (``biotrack.plants.protocol``).
    """

    scenario: dict
    seed: int
    run_ids: np.ndarray
    time: np.ndarray
    reference: np.ndarray
    v_d: np.ndarray
    w_d: np.ndarray
    true_pose: np.ndarray
    measurement: np.ndarray
    estimate: np.ndarray
    covariance: np.ndarray
    v: np.ndarray
    w: np.ndarray
    wheel_speeds: np.ndarray
    v_s: np.ndarray | None = None
    measurement_status: np.ndarray | None = None
    injected_faults: np.ndarray | None = None
    plant_signals: dict = field(default_factory=dict)

    @property
    def name(self):
        return self.scenario.get("name", "scenario")

    @property
    def runs(self):
        return self.true_pose.shape[0]

    @property
    def steps(self):
        return self.v.shape[1]

    @property
    def dt(self):
        return float(self.time[1] - self.time[0])

    def status_counts(self):
        """{"used": (runs,), "partial": ..., "missing", "rejected", "repaired"}: steps with each status."""
        from ..estimation.health import STATUS_NAMES

        status = self.measurement_status
        if status is None:
            status = np.full((self.runs, self.steps + 1), int(STATUS_NAMES["used"]), dtype=np.int8)
        return {name: np.count_nonzero(status & int(flag), axis=1) for name, flag in STATUS_NAMES.items()}

    def consistency(self, probability=0.95):
        """NEES and NIS of the filter over the runs against chi-square intervals (``biotrack.consistency``)."""
        from .consistency import consistency

        return consistency(self, probability)

    def metrics(self):
        """Per-run and summary metrics (``biotrack.metrics``)."""
        from .metrics import compute_metrics

        return compute_metrics(self)

    # ---- figures ---------------------------------------------------------------------------------

    def plot(self, run=0, path=None):
        """The report's three-panel figure of run ``run`` (position, angular and linear velocity against the
        reference; measurements and estimate where there are); written to ``path`` (.png, .svg, .pdf) when
        given. Returns the matplotlib Figure (``biotrack.report.run_figures.plot_run``)."""
        from ..report.run_figures import plot_run, save_figure

        fig = plot_run(self, run)
        if path is not None:
            save_figure(fig, path)
        return fig

    def animate(self, path, run=0, fps=25):
        """Write run ``run`` as an animation, ``.gif`` or ``.mp4`` (``biotrack.report.run_figures.animate_run``)."""
        from ..report.run_figures import animate_run

        return animate_run(self, path, run=run, fps=fps)

    # ---- files -----------------------------------------------------------------------------------

    def save(self, path):
        """Write to a compressed ``.npz`` file (the scenario travels along as TOML-ready JSON)."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}
        arrays.update({_SIGNAL + name: values for name, values in self.plant_signals.items()})
        meta = {"format": _FORMAT, "scenario": self.scenario, "seed": self.seed}
        with open(path, "wb") as fh:
            np.savez_compressed(fh, _meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path):
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["_meta"]))
            if meta.get("format") != _FORMAT:
                raise ValueError(f"{path}: not a biotrack result file")
            arrays = {name: data[name] for name in data.files if name != "_meta" and not name.startswith(_SIGNAL)}
            signals = {name[len(_SIGNAL) :]: data[name] for name in data.files if name.startswith(_SIGNAL)}
        return cls(scenario=meta["scenario"], seed=meta["seed"], plant_signals=signals, **arrays)

    # ---- tables ----------------------------------------------------------------------------------

    def to_dataframe(self):
        """One row per run and time: poses (true, measured, estimated, reference) and the commands.

        Commands belong to the interval that starts at their time, so the last time has none (NaN).
        """
        import pandas as pd

        runs, n = self.runs, self.time.size

        def pad(a):  # (runs, steps) -> (runs, steps + 1), NaN at the final time
            return np.concatenate([a, np.full((runs, 1), np.nan)], axis=1).ravel()

        cols = {"run": np.repeat(self.run_ids, n), "t": np.tile(self.time, runs)}
        for prefix, poses in (("", self.true_pose), ("meas_", self.measurement), ("est_", self.estimate)):
            for i, axis in enumerate(("x", "y", "theta")):
                cols[prefix + axis] = poses[..., i].ravel()
        for i, axis in enumerate(("x", "y", "theta")):
            cols["ref_" + axis] = np.tile(self.reference[:, i], runs)
        cols["v"], cols["w"] = pad(self.v), pad(self.w)
        cols["wheel_left"], cols["wheel_right"] = pad(self.wheel_speeds[..., 0]), pad(self.wheel_speeds[..., 1])
        if self.v_s is not None:
            cols["v_s"] = pad(self.v_s)
        if self.measurement_status is not None:
            cols["status"] = self.measurement_status.ravel()
        return pd.DataFrame(cols)
