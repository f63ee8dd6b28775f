"""The record a simulation returns: every signal of every run and step, with save/load and a dataframe."""

import json
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

_SIGNAL = "signal:"  # the prefix of a plant signal's array in a saved result
_FORMAT = "biotrack-result-1"
_OPTIONAL = ("v_s", "measurement_status", "injected_faults", "readings")
_FINITE = ("time", "reference", "v_d", "w_d", "true_pose", "estimate", "covariance", "v", "w", "wheel_speeds", "v_s")
"""Arrays that hold no NaN in a sound result (a measurement may: a dropped reading is NaN)."""
_IN_LOOP_ORDER = ("v", "w", "v_s", "wheel_speeds", "true_pose", "estimate", "covariance")
"""The histories in the order a step of the loop makes them: the first non-finite one is where it went wrong."""
ROLES = ("controller", "filter", "plant")
"""The components a result records (``SimResult.components``)."""
SOURCES = ("scenario", "given")
"""Where a component came from: built from the scenario, or given to ``simulate``."""
_NOT_ARRAYS = ("scenario", "seed", "plant_signals", "components", "filter")
"""The fields that are no arrays of the file: its metadata, the signals (each its own member), the filter (not saved)."""


class ResultFileError(ValueError):
    """A file that is not a sound biotrack result (``SimResult.load``)."""


def _sound_components(components):
    """A ``SimResult.components`` as a file may hold it: {role: {"class": str, "source": one of SOURCES}}."""
    return isinstance(components, dict) and all(
        role in ROLES and isinstance(entry, dict) and set(entry) == {"class", "source"} and isinstance(entry["class"], str)
        and entry["source"] in SOURCES for role, entry in components.items())


def _layout(runs, steps):
    """Each array's shape and dtype kind ("f": float64, "i": integer, "b": int8) for runs and steps."""
    times = steps + 1
    return {
        "run_ids": ((runs,), "i"), "time": ((times,), "f"), "reference": ((times, 3), "f"), "v_d": ((times,), "f"),
        "w_d": ((times,), "f"), "true_pose": ((runs, times, 3), "f"), "measurement": ((runs, times, 3), "f"),
        "estimate": ((runs, times, 3), "f"), "covariance": ((runs, times, 3, 3), "f"), "v": ((runs, steps), "f"),
        "w": ((runs, steps), "f"), "wheel_speeds": ((runs, steps, 2), "f"), "v_s": ((runs, steps), "f"),
        "measurement_status": ((runs, times), "b"), "injected_faults": ((runs, times), "b"),
        "readings": ((runs, times, None, None), "f"),  # (parts, m): the sensor's (checked against the scenario)
    }


def _header(zf, info):
    """(shape, dtype) of an .npy member from its header alone, checked against its declared size."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read is None:
            raise ValueError(f"an .npy version {version} that biotrack does not write")
        shape, _, dtype = read(fh, max_header_size=10_000)
        offset = fh.tell()
    if dtype.hasobject:
        raise ValueError("holds Python objects (biotrack never writes them; they would need pickle)")
    if info.file_size != offset + dtype.itemsize * int(np.prod(shape, dtype=object)):
        raise ValueError(f"declares {info.file_size} bytes for an array of shape {shape}")
    return shape, dtype


@dataclass(frozen=True)
class SimResult:
    """Histories of a batch of runs; ``runs`` is the batch, ``steps`` the number of control steps.

    Poses have shape (runs, steps + 1, 3) at the times ``time`` (steps + 1,); commands, wheel speeds
    and the shunting state v_s have one entry per control step (runs, steps[, 2]). ``v_s`` is None
    for a controller without a shunting neuron. ``covariance`` is the filter's P, (runs, steps + 1, 3, 3).
    ``measurement_status`` (runs, steps + 1), int8, holds the ``StepStatus`` flags of each filter step
    (what was done with that measurement: used, partial, missing, rejected, plus repaired); the first
    measurement, which starts the filter, is "used". ``injected_faults`` (runs, steps + 1), int8, holds
    the flags of the sensor faults injected into each measurement (``biotrack.sensors.faults``: OUTLIER,
    DROPOUT, STUCK, BIAS), or is None when the scenario injects none. ``plant_signals`` holds the
    plant's extra signals per control step, {name: (runs, steps)} (``biotrack.plants.protocol``).
    ``readings`` (runs, steps + 1, parts, m) holds what a sensor other than the thesis's read, each sample's
    parts (one, or one per landmark: (range, bearing)), NaN where nothing was read; ``measurement`` is then
    the pose it read (NaN where it reads none: the heading of a position, all of a landmark reading). None
    for the thesis's sensor, whose reading is ``measurement``.
    ``components`` records what ran, {role: {"class": its class's name, "source": "scenario" or "given"}}
    for the controller, the filter and the plant (``ROLES``; "given": passed to ``simulate`` in place of the
    scenario's); it is saved with the result ({} for a result that does not say). ``filter`` is the filter
    object that ran, kept in memory for ``consistency()`` and not saved (None for a loaded result).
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
    readings: np.ndarray | None = None
    components: dict = field(default_factory=dict)
    filter: object = field(default=None, repr=False, compare=False)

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
        """NEES and NIS of the filter that ran over the runs against chi-square intervals (``biotrack.consistency``)."""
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

    def non_finite(self):
        """Where the first non-finite number of the histories is, as a sentence; None when all are finite.

        The histories are searched in the order a step makes them (command, plant, filter), so the
        sentence names what went wrong first: "run 3 went non-finite at step 17 (t = 0.17 s): v is nan".
        """
        first = None
        for name in _IN_LOOP_ORDER:
            values = getattr(self, name)
            if values is None:
                continue
            bad = ~np.isfinite(values.reshape(values.shape[0], values.shape[1], -1)).all(axis=2)
            if not bad.any():
                continue
            runs, steps = np.nonzero(bad)
            k = int(steps.min())
            i = int(runs[steps == k][0])
            if first is None or k < first[0]:
                first = (k, i, name, np.ravel(values[i, k])[~np.isfinite(np.ravel(values[i, k]))][0])
        if first is None:
            return None
        k, i, name, value = first
        return (f"run {int(self.run_ids[i])} went non-finite at step {k} (t = {self.time[k]:g} s): "
                f"{name} is {value}")

    def save(self, path):
        """Write to a compressed ``.npz`` file (the scenario travels along as TOML-ready JSON), whole or not
        at all: under a temporary name in the same folder, renamed over ``path`` when complete."""
        from ..runtime.outputs import atomic_file

        arrays = {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}
        arrays.update({_SIGNAL + name: values for name, values in self.plant_signals.items()})
        meta = {"format": _FORMAT, "scenario": self.scenario, "seed": self.seed, "components": self.components}
        with atomic_file(path) as fh:
            np.savez_compressed(fh, _meta=np.array(json.dumps(meta, allow_nan=False)), **arrays)

    @classmethod
    def load(cls, path, max_bytes=None):
        """Read a file ``save`` wrote. Anything else raises ``ResultFileError`` (a ``ValueError``) saying
        what is wrong: not an archive, unknown or missing arrays, a dtype, shape or size that does not
        fit, non-finite histories, or more bytes than ``max_bytes`` (default: the memory available), read
        from the archive's declared sizes before anything is decompressed. Never unpickles."""
        try:
            return cls._load(Path(path), max_bytes)
        except ResultFileError:
            raise
        except (ValueError, KeyError, TypeError, EOFError, OSError, RecursionError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
            if isinstance(exc, FileNotFoundError):
                raise
            raise ResultFileError(f"{path}: not a sound biotrack result file: {exc}") from None

    @classmethod
    def _load(cls, path, max_bytes):
        from ..runtime.resources import available_memory

        def fail(message):
            raise ResultFileError(f"{path}: not a sound biotrack result file: {message}")

        if not zipfile.is_zipfile(path):
            fail("not an .npz archive")
        with zipfile.ZipFile(path) as zf:
            infos = {info.filename: info for info in zf.infolist()}
            names = {n[:-4] for n in infos if n.endswith(".npy")}
            signal_names = {n for n in names if n.startswith(_SIGNAL)}
            names -= signal_names
            known = {f.name for f in fields(cls)} - set(_NOT_ARRAYS)
            if len(names) + len(signal_names) != len(infos) or not names <= known | {"_meta"}:
                fail(f"unknown members {sorted(set(infos) - {n + '.npy' for n in known | {'_meta'}})}")
            missing = (known - set(_OPTIONAL)) | {"_meta"}
            if not missing <= names:
                fail(f"missing arrays {sorted(missing - names)}")
            limit = available_memory() if max_bytes is None else max_bytes
            total = sum(info.file_size for info in infos.values())  # as declared: nothing read yet
            if limit is not None and total > limit:
                fail(f"its arrays declare {total} bytes, more than the {limit} allowed")
            headers = {name: _header(zf, infos[name + ".npy"]) for name in names | signal_names}
            shape, dtype = headers.pop("_meta")
            if shape != () or dtype.kind != "U" or dtype.itemsize > 4 * 10**7:
                fail("its metadata is not one string")
            meta = json.loads(str(np.lib.format.read_array(zf.open(infos["_meta.npy"]), allow_pickle=False)))
            if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                fail(f"its format is not {_FORMAT!r}")
            seed, scenario = meta.get("seed"), meta.get("scenario")
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0 or not isinstance(scenario, dict):
                fail("its metadata needs a scenario (a table) and a seed (an integer >= 0)")
            components = meta.get("components", {})
            if not _sound_components(components):
                fail(f"its components must map roles among {', '.join(ROLES)} to a class's name and a source among {', '.join(SOURCES)}")
            pose_shape, command_shape = headers["true_pose"][0], headers["v"][0]
            if len(pose_shape) != 3 or len(command_shape) != 2 or min(pose_shape[0], command_shape[1]) < 1:
                fail(f"true_pose has shape {pose_shape} and v {command_shape}: not (runs, steps + 1, 3) and (runs, steps)")
            runs, steps = pose_shape[0], command_shape[1]
            layout = _layout(runs, steps)
            for name, (shape, dtype) in headers.items():
                want, kind = layout.get(name, ((runs, steps), "f"))  # a plant signal: one value per step
                if len(shape) != len(want) or any(w is not None and s != w for s, w in zip(shape, want)):
                    fail(f"{name} has shape {shape}; {runs} runs of {steps} steps give {want}")
                if (kind == "f" and dtype != np.float64) or (kind == "b" and dtype != np.int8) or (kind == "i" and dtype.kind not in "iu"):
                    fail(f"{name} has dtype {dtype}")
            arrays = {name: np.lib.format.read_array(zf.open(infos[name + ".npy"]), allow_pickle=False) for name in headers}
        from ..scenario import Scenario

        try:
            sc = Scenario.from_dict(scenario, source="of the file")
        except ValueError as exc:
            fail(str(exc))
        if sc.steps != steps:
            fail(f"its scenario has {sc.steps} steps, its arrays {steps}")
        if ("readings" in arrays) == sc.sensor.is_thesis:
            fail(f"its scenario's {sc.sensor.type} sensor {'keeps no' if sc.sensor.is_thesis else 'needs its'} readings")
        if "readings" in arrays and arrays["readings"].shape[2:] != (len(sc.sensor.parts()), sc.sensor.kind.SIZE):
            fail(f"readings has shape {arrays['readings'].shape}; its scenario's sensor reads {len(sc.sensor.parts())} x {sc.sensor.kind.SIZE} a sample")
        for name in _FINITE:
            if name in arrays and not np.all(np.isfinite(arrays[name])):
                fail(f"{name} holds non-finite values")
        signals = {name[len(_SIGNAL):]: arrays.pop(name) for name in signal_names}
        return cls(scenario=scenario, seed=seed, plant_signals=signals, components=components, **arrays)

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
