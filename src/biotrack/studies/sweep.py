"""Sweeps: a design over dotted scenario keys, run on a Dask cluster, results in Parquet, resumable.

A sweep file (TOML; ``biotrack/sweeps/*.toml`` ship and load by name) names the scenarios (shipped
names or files), ``runs``, ``seed``, an optional ``chunk`` (runs per part) and a design over dotted
scenario keys: ``[grid]`` (key = list of values, every combination), ``[random]`` or ``[lhs]``
(key = [low, high], ``n`` points from ``design_seed``: uniform draws, or scipy's Latin hypercube) and
``[common]`` (keys set in every point). With a grid and a sample, every grid point meets every
sampled point, on every scenario. Every point runs the same run ids from the same seed (common random
numbers), so points differ by their parameters alone; a run gives the same numbers in any chunk, on
any worker, so the results depend on neither.

``run_sweep`` runs a sweep on a local Dask cluster (worker processes on one compiled thread each) or
on the cluster at ``scheduler``, and writes ``DIR/parts/point-<id>/runs-<lo>-<hi>.parquet`` (each
part whole or absent: written to a temporary name, flushed to the disk and renamed; every part has
the same columns, and the folders are not Hive partitions, so that any Parquet reader takes
``DIR/parts`` as it is) and ``DIR/sweep.json`` (the design, a digest of the sweep, the versions);
``resume=True`` reads every part there whole and writes the others (the missing and those it cannot
read). The output folder and the sweep's size are checked before anything runs; every wait on the
cluster is bounded and a lost worker survived. ``load_results(DIR)`` gives every row as one
DataFrame; ``write_report(DIR)`` the best settings per metric, the Pareto front of peak speed against
steady tracking error, and sensitivity figures.

A run that went non-finite (a metric that every sound run has, outside ``MAY_BE_UNDEFINED``, with no
value: what ``biotrack run`` refuses with exit 1) is recorded as it came and flagged: the ``diverged``
column of the results, ``diverged_runs`` of the point table. A point with any such run is never
ranked (best settings, runner-up, Pareto front, sensitivity lines) and the report lists it; the sweep
says so when it ends.
"""

import hashlib
import importlib
import itertools
import json
import math
import os
import shutil
import sys
import tempfile
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from .. import Metrics, __version__, load_scenario, simulate_metrics
from ..analysis.metrics import MAY_BE_UNDEFINED, METRICS, PLANT_METRICS
from ..runtime.resources import MAX_RUNS
from ..scenario import Scenario, read_document, shipped_names

SWEEP_KEYS = ("name", "description", "scenario", "runs", "seed", "chunk", "common", "grid", "random", "lhs")
TASK_SECONDS = 1.0
"""The work a task is sized to by default: a trivial Dask task costs about 2 ms, so tasks of a few
runs waste the cluster, while tasks much longer than a second balance badly at the end."""
INSTALL = "pip install 'biotrack[sweep]'"
FORMAT = 2
PARETO = ("peak_speed", "steady_tracking_rmse")
HIGHER_IS_BETTER = frozenset({"measurements_used"})
NEARER_ZERO_IS_BETTER = frozenset({"initial_speed_jump"})
"""Metrics where more is better, and where nearer 0 is (a jump either way); for every other one, less is."""


class MissingExtra(ImportError):
    """Dask's distributed scheduler or pyarrow is not installed (the ``sweep`` extra)."""


class SweepError(RuntimeError):
    """A sweep that could not run to its end: an unreachable or mismatched cluster, a failed task."""


def require_extra(*modules):
    """Import the sweep extra's modules, or raise ``MissingExtra`` naming the install command."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            raise MissingExtra(f"biotrack sweep needs {name}, which is not installed: {INSTALL}") from None


# ---- the sweep file ------------------------------------------------------------------------------


def _fail(source, message):
    raise ValueError(f"sweep {source}: {message}")


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _dotted(source, section, table):
    """The dotted keys of a TOML table: ``controller.B = 1`` and ``"controller.B" = 1`` are one key."""
    out = {}

    def walk(table, prefix):
        for key, value in table.items():
            dotted = f"{prefix}{key}"
            if isinstance(value, dict):
                walk(value, f"{dotted}.")
            elif dotted in out:
                _fail(source, f"{section}.{dotted} is given twice")
            else:
                out[dotted] = value

    if not isinstance(table, dict):
        _fail(source, f"{section} must be a table of dotted scenario keys, got {table!r}")
    walk(table, "")
    return out


def _lookup(doc, dotted):
    """The value at a dotted key of a scenario document, or None."""
    for part in dotted.split("."):
        if not isinstance(doc, dict) or part not in doc:
            return None
        doc = doc[part]
    return doc


def _grid(source, table):
    grid = _dotted(source, "grid", table)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            _fail(source, f"grid.{key} must be a non-empty list of values, got {values!r}")
        for i, value in enumerate(values):
            if value in values[:i]:
                _fail(source, f"grid.{key} lists {value!r} twice")
    return grid


def _sample_section(source, section, table):
    """(n, design_seed, {key: (low, high)}) of a ``[random]`` or ``[lhs]`` table."""
    if not isinstance(table, dict):
        _fail(source, f"{section} must be a table of key = [low, high] with n and design_seed, got {table!r}")
    table = dict(table)
    n = table.pop("n", None)
    if not _is_int(n) or n < 1:
        _fail(source, f"{section}.n must be an integer >= 1 (the number of points drawn), got {n!r}")
    design_seed = table.pop("design_seed", 0)
    if not _is_int(design_seed) or design_seed < 0:
        _fail(source, f"{section}.design_seed must be an integer >= 0, got {design_seed!r}")
    bounds = {}
    for key, value in _dotted(source, section, table).items():
        if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)):
            _fail(source, f"{section}.{key} must be [low, high], two finite numbers, got {value!r}")
        if not value[0] < value[1]:
            _fail(source, f"{section}.{key} must have low < high, got {value!r}")
        bounds[key] = tuple(value)
    if not bounds:
        _fail(source, f"{section} must give at least one key = [low, high]")
    return n, design_seed, bounds


def _draw(section, n, design_seed, bounds, integer):
    """The sampled points: uniform draws, or a Latin hypercube (each key's range cut into n equal
    bins, one point in each); an integer key takes the integers low..high with equal chances."""
    if section == "lhs":
        from scipy.stats import qmc

        try:
            unit = qmc.LatinHypercube(d=len(bounds), rng=design_seed).random(n)
        except TypeError:  # scipy before 1.15 calls it seed
            unit = qmc.LatinHypercube(d=len(bounds), seed=design_seed).random(n)
    else:
        unit = np.random.default_rng(design_seed).random((n, len(bounds)))
    points = []
    for row in unit:
        point = {}
        for (key, (lo, hi)), u in zip(bounds.items(), row):
            point[key] = int(min(hi, math.floor(lo + u * (hi - lo + 1)))) if integer[key] else float(lo + u * (hi - lo))
        points.append(point)
    return points


def _kind(values):
    """The Parquet column type of a swept key's values."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(_is_int(v) for v in values):
        return "int"
    if all(_is_number(v) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"  # lists, tables: the column holds their JSON text


@dataclass(frozen=True)
class Point:
    """One setting of the swept keys on one scenario; ``settings`` holds the values the scenario took."""

    id: int
    scenario: str
    settings: dict


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: every point built into a scenario before anything runs."""

    name: str
    description: str
    scenarios: tuple
    runs: int
    seed: int
    chunk: int | None
    common: dict
    keys: tuple
    kinds: dict
    design: dict
    points: tuple
    digest: str
    built: tuple = field(repr=False, compare=False)

    def scenario(self, point):
        """The ``Scenario`` of a point (by id)."""
        return self.built[point]

    @classmethod
    def from_dict(cls, doc, source="<dict>", name="sweep", folder=None, progress=None):
        """Validate a sweep document; scenario files are looked for beside ``folder`` as well.
        ``progress(done, total)`` is called as the points are built (every point is a scenario checked
        whole)."""
        if not isinstance(doc, dict):
            _fail(source, "a sweep must be a table")
        for key in doc:
            if key not in SWEEP_KEYS:
                _fail(source, f"{key} is not a known key (known: {', '.join(SWEEP_KEYS)})")
        name = doc.get("name", name)
        description = doc.get("description", "")
        for key, value in (("name", name), ("description", description)):
            if not isinstance(value, str):
                _fail(source, f"{key} must be a string, got {value!r}")
        scenarios = doc.get("scenario")
        scenarios = [scenarios] if isinstance(scenarios, str) else scenarios
        if not isinstance(scenarios, list) or not scenarios or not all(isinstance(s, str) and s for s in scenarios):
            _fail(source, f"scenario must name a scenario (a shipped name or a file) or a list of them, got {doc.get('scenario')!r}")
        if len(set(scenarios)) != len(scenarios):
            _fail(source, f"scenario lists a scenario twice: {scenarios!r}")
        runs, seed, chunk = doc.get("runs"), doc.get("seed"), doc.get("chunk")
        if not _is_int(runs) or not 1 <= runs <= MAX_RUNS:
            _fail(source, f"runs must be an integer from 1 to {MAX_RUNS:.0e} (runs per point, as biotrack run's --runs), got {runs!r}")
        if not _is_int(seed) or seed < 0:
            _fail(source, f"seed must be an integer >= 0 (every point runs this seed), got {seed!r}")
        if chunk is not None and (not _is_int(chunk) or not 1 <= chunk <= runs):
            _fail(source, f"chunk must be an integer from 1 to runs ({runs}), got {chunk!r}")

        common = _dotted(source, "common", doc.get("common", {}))
        grid = _grid(source, doc.get("grid", {}))
        samples = [s for s in ("random", "lhs") if s in doc]
        if len(samples) > 1:
            _fail(source, "give [random] or [lhs], not both")
        sample = (samples[0], *_sample_section(source, samples[0], doc[samples[0]])) if samples else None
        sections = [("common", common), ("grid", grid)] + ([(sample[0], sample[3])] if sample else [])
        owner = {}
        for section, keys in sections:
            for key in keys:
                if key == "seed":
                    _fail(source, f"{section}.seed: every point runs the sweep's seed (common random numbers); set seed at the top")
                if key in owner:
                    _fail(source, f"{key} is set in both {owner[key]} and {section}")
                owner[key] = section
        check_size(source, len(scenarios), grid, sample, runs, chunk)

        resolved, bases = _scenarios(source, scenarios, common, folder)
        sampled = _sample_points(source, sample, bases) if sample else [{}]
        combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
        keys = tuple(grid) + (tuple(sample[3]) if sample else ())
        total = len(scenarios) * len(combos) * len(sampled)
        points, built = [], []
        last_report = time.monotonic()
        if progress:
            progress(0, total)
        for s, path in zip(scenarios, resolved):
            scenario_source, base = read_document("scenarios", "scenario", path)
            base = _set(base, common)
            held_as = {}  # (key, type of the value given) -> the type the scenario holds it as
            for values in ({**g, **r} for g in combos for r in sampled):
                try:
                    sc = Scenario.from_dict(_set(base, values), source=scenario_source)
                except ValueError as exc:
                    shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
                    _fail(source, f"point {len(points)} ({shown}): {exc}")
                points.append(Point(len(points), s, _held(sc, values, keys, held_as)))
                built.append(sc)
                if progress and (time.monotonic() - last_report > 0.2 or len(points) == total):
                    progress(len(points), total)
                    last_report = time.monotonic()
        kinds = {k: _kind([p.settings[k] for p in points]) for k in keys}
        design = {"grid": grid}
        if sample:
            design[sample[0]] = {"n": sample[1], "design_seed": sample[2], **{k: list(b) for k, b in sample[3].items()}}
        # the digest: what the sweep says (keys dotted however the file wrote them), the scenarios it
        # starts from and every point drawn (so that another scipy's Latin hypercube is another sweep)
        said = {"name": name, "description": description, "runs": runs, "seed": seed, "chunk": chunk, "common": common,
                "design": design, "points": [[p.scenario, p.settings] for p in points]}
        content = {"sweep": said, "scenarios": [base.to_dict() for base in bases]}
        digest = hashlib.sha256(json.dumps(content, sort_keys=True, default=repr).encode()).hexdigest()
        return cls(name, description, tuple(scenarios), runs, seed, chunk, common, keys, kinds, design,
                   tuple(points), digest, tuple(built))


def _set(doc, values):
    """A copy of a scenario document with each dotted key set (the tables on the keys' paths copied, the
    rest shared)."""
    out = dict(doc)
    for key, value in values.items():
        table, parts = out, key.split(".")
        for part in parts[:-1]:
            inner = table.get(part)
            table[part] = dict(inner) if isinstance(inner, dict) else {}
            table = table[part]
        table[parts[-1]] = value
    return out


def _held(sc, values, keys, held_as):
    """The swept values as the scenario holds them (2 -> 2.0 for a float key): read from its document for
    the first value of each key and type, then converted the same way (the scenario's document is the
    slow part of building a point)."""
    settings, held = {}, None
    for k in keys:
        value = values[k]
        simple = type(value) in (bool, int, float, str)
        kind = (k, type(value))
        if not simple or kind not in held_as:
            held = sc.to_dict() if held is None else held
            found = _lookup(held, k)
            found = value if found is None else found
            if simple:
                held_as[kind] = type(found) if type(found) in (bool, int, float, str) else None
            settings[k] = found
            continue
        convert = held_as[kind]
        settings[k] = value if convert is None or convert is type(value) else convert(value)
    return settings


POINT_BYTES = 40_000
"""Bytes a point takes while a sweep is validated and run (its built scenario, its settings, its manifest
entry and its share of the client's task lists): about 25 kB measured (tracemalloc, line-noise)."""
PART_BYTES = 2_000
"""Bytes of the client per part (its run range, its task, its future and its row in the manifest's
count): about 1 kB measured."""
MAX_POINTS = 10**7
"""The most points a sweep may have, whatever the memory (each is a scenario built and checked: about
1 ms of the client each)."""


def check_size(source, scenarios, grid, sample, runs, chunk, available=None):
    """Refuse a sweep whose points or parts would not fit in the memory available (``resources``), before
    any point is built: its size is the scenarios x the grid's combinations x the sample's n."""
    from ..runtime.resources import USABLE, _size, available_memory

    sizes = [("scenario", scenarios)] + [(f"grid.{k}", len(v)) for k, v in grid.items()] + ([(f"{sample[0]}.n", sample[1])] if sample else [])
    points = math.prod(n for _, n in sizes)
    shown = " x ".join(f"{n} ({what})" for what, n in sizes)
    if points > MAX_POINTS:
        _fail(source, f"{shown} = {points} points, more than the {MAX_POINTS:.0e} a sweep may have: split it into sweeps")
    parts = points * math.ceil(runs / (chunk or runs))  # a chunk sized by the cluster is checked again once known
    need = points * POINT_BYTES + parts * PART_BYTES
    have = available_memory() if available is None else available
    if have is not None and need > USABLE * have:
        _fail(source, f"{shown} = {points} points{f' in {parts} parts (runs / chunk each)' if parts > points else ''} need about "
                      f"{_size(need)} to validate and run, more than the {_size(have)} of memory available: "
                      "fewer points, or a larger chunk, or split it into sweeps")
    return need


def _scenarios(source, names, common, folder):
    """(path or shipped name, scenario with the common keys) of each named scenario; a file is looked
    for beside the sweep file."""
    resolved, bases = [], []
    for name in names:
        local = None if folder is None else Path(folder) / name
        path = str(local) if name not in shipped_names("scenarios") and local is not None and local.is_file() else name
        try:
            bases.append(load_scenario(path, common))
        except ValueError as exc:
            _fail(source, f"{exc}{' (with the keys of [common])' if common else ''}")
        resolved.append(path)
    return resolved, bases


def _sample_points(source, sample, bases):
    """The points of a [random] or [lhs] section; a key the scenarios hold as an integer draws integers."""
    section, n, design_seed, bounds = sample
    integer = {}
    for key in bounds:
        values = [_lookup(base.to_dict(), key) for base in bases]
        if any(v is not None and not _is_number(v) for v in values):
            _fail(source, f"{section}.{key} must be a numeric scenario key, but the scenarios hold {', '.join(map(repr, values))}")
        integer[key] = any(_is_int(v) for v in values)
        if integer[key] and not all(_is_int(b) for b in bounds[key]):
            _fail(source, f"{section}.{key} is an integer key: its [low, high] must be integers, got {list(bounds[key])}")
    return _draw(section, n, design_seed, bounds, integer)


def shipped_sweeps():
    """Names of the sweeps shipped with biotrack."""
    return shipped_names("sweeps")


def _read_sweep(name_or_path):
    """(source, document, name, folder) of a shipped sweep or a sweep file."""
    source, doc = read_document("sweeps", "sweep", name_or_path)
    path = Path(str(name_or_path))
    shipped = source == repr(str(name_or_path))
    name = str(name_or_path) if shipped else path.stem
    if isinstance(doc.get("name"), str):
        name = doc["name"]
    return source, doc, name, None if shipped else path.parent


def sweep_name(name_or_path):
    """The name of a sweep (its ``name``, or the file's stem), read without validating its points: what
    the default output folder, ``biotrack-sweep-NAME``, is named by."""
    return _read_sweep(name_or_path)[2]


def load_sweep(name_or_path, progress=None):
    """A shipped sweep by name (``shipped_sweeps()``) or a TOML file by path, validated point by point;
    ``progress(done, total)`` as the points are built."""
    source, doc, name, folder = _read_sweep(name_or_path)
    return Sweep.from_dict(doc, source=source, name=name, folder=folder, progress=progress)


# ---- running on a cluster ------------------------------------------------------------------------


def _worker_facts_function():
    """A function that cloudpickle ships by value (it is local), so that a worker without biotrack, or
    with another one, can still say which it has."""

    def facts():
        import os

        try:
            import biotrack

            version, error = biotrack.__version__, None
        except Exception as exc:  # a worker without biotrack: say so, do not fail here
            version, error = None, f"{type(exc).__name__}: {exc}"
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return {"biotrack": version, "error": error, "compiled_threads": os.environ.get("BIOTRACK_THREADS"), "cpus": cpus}

    return facts


CALL_SECONDS = 60
"""The bound on a call to the scheduler or to every worker (their facts, the workers' list)."""
WARM_SECONDS = 900
"""The bound on the warm-up: the first worker compiles the kernels the cache lacks (20-100 s on a busy
2-core machine), the others load them."""
STALL_SECONDS = 300
"""The bound on a wait during the sweep with no task finishing (beyond the tasks' own expected length)."""
NO_WORKER_SECONDS = 60
"""How long the cluster may have no worker at all before the sweep stops (a LocalCluster's nannies
restart a killed worker in seconds)."""
POLL_SECONDS = 0.5


def _workers(client):
    """{address: threads} of the workers the scheduler has now (bounded: ``CALL_SECONDS``)."""
    try:
        return client.nthreads(callback_timeout=CALL_SECONDS)
    except Exception as exc:
        raise SweepError(f"the Dask scheduler did not answer in {CALL_SECONDS} s ({type(exc).__name__}: {exc})") from None


def _completed(client, futures, phase, bound):
    """Yield the futures as they finish (their result, or raise ``SweepError`` for a failed one). A worker
    lost on the way is survived: the scheduler gives its tasks to the others (the tasks here are never
    tied to one worker). Raises ``SweepError`` when no future has finished for ``bound`` s, or the
    cluster has had no worker for ``NO_WORKER_SECONDS``: every wait on the cluster is bounded."""
    from distributed import wait

    pending = set(futures)
    last = time.monotonic()
    workerless_since = None
    while pending:
        try:
            done, pending = wait(pending, timeout=POLL_SECONDS, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        now = time.monotonic()
        for future in done:
            last = now
            try:
                result = future.result()
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # a task's error, or a future cancelled (asyncio's CancelledError)
                client.cancel(list(pending))
                text = f"{type(exc).__name__}: {exc}"
                if type(exc).__name__ == "KilledWorker":
                    text = f"{exc}: a task on each of the workers that died in turn kills the worker that runs it (out of memory, or a crash)"
                raise SweepError(f"{phase}: a task failed: {text}") from None
            yield result
        if done:
            continue
        if not _workers(client):
            workerless_since = workerless_since or now
            if now - workerless_since > NO_WORKER_SECONDS:
                client.cancel(list(pending))
                raise SweepError(f"{phase}: the cluster has had no worker for {NO_WORKER_SECONDS} s (they died or left): "
                                 "start workers and rerun with --resume")
        else:
            workerless_since = None
        if now - last > bound:
            client.cancel(list(pending))
            raise SweepError(f"{phase}: no task finished in {bound:.0f} s ({len(pending)} waiting): the workers are stuck or far "
                             "slower than measured; the parts written stay, and --resume finishes the sweep")


def _check_workers(client, log):
    """Refuse a cluster whose workers run another biotrack; warn of oversubscribed ones. A worker that
    does not answer within ``CALL_SECONDS`` (or dies meanwhile) is left out of the check."""
    try:
        facts = client.run(_worker_facts_function(), on_error="ignore", callback_timeout=CALL_SECONDS)
    except Exception as exc:
        raise SweepError(f"the workers did not say which biotrack they run within {CALL_SECONDS} s ({type(exc).__name__}: {exc})") from None
    wrong = [f"{addr} has {f['error'] or 'biotrack ' + f['biotrack']}" for addr, f in sorted(facts.items()) if f["biotrack"] != __version__]
    if wrong:
        raise SweepError(f"workers do not run this biotrack ({__version__}): {'; '.join(wrong)}. "
                         "Install the same biotrack on every worker.")
    for addr, nthreads in sorted(_workers(client).items()):
        f = facts.get(addr)
        if f is None:
            continue
        compiled = int(f["compiled_threads"]) if (f["compiled_threads"] or "").isdigit() else f["cpus"]
        if nthreads * compiled > f["cpus"] and log:
            log(f"warning: worker {addr} runs {nthreads} task thread(s) x {compiled} compiled thread(s) on {f['cpus']} "
                "core(s): start workers with BIOTRACK_THREADS=1 and --nthreads 1 to not oversubscribe them")
    return facts


QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}
"""Dask settings of the local cluster: no statistical profiler (it samples every worker thread 100
times a second, and a task here is one compiled call), and the event-loop checks and system monitor
at a slower pace. Idle, they cut a worker's CPU from about 21 to 4 ms a second and the scheduler's
from 35 to 8, which on a busy machine is the share of the CPU the sweep does not get."""


def _patient_nanny():
    """Dask's Nanny, giving its worker 30 s to exit on close instead of 4: a worker that compiled the
    kernels takes a second or more to exit (freeing the compiler), more on a busy machine, and would
    otherwise be killed with a warning."""
    from distributed import Nanny

    class PatientNanny(Nanny):
        async def close(self, timeout=30, reason="nanny-close"):
            return await super().close(timeout=timeout, reason=reason)

    return PatientNanny


@contextmanager
def _cluster(scheduler, workers):
    """(client, description) of the cluster at ``scheduler``, else of a new LocalCluster; the client is
    closed before the cluster."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except Exception as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            try:
                client.wait_for_workers(1, timeout=30)
            except Exception:
                raise SweepError(f"the Dask scheduler at {scheduler} has no workers (waited 30 s)") from None
            yield client, f"the cluster at {scheduler} ({len(_workers(client))} workers)"
        return
    import dask

    n = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
    with dask.config.set(QUIET_CLUSTER), LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
        env={"BIOTRACK_THREADS": "1"}, worker_class=_patient_nanny(),
    ) as cluster, Client(cluster) as client:
        try:
            client.wait_for_workers(n, timeout=120)
        except TimeoutError:
            raise SweepError(f"the local cluster's {n} workers did not all start in 120 s ({len(_workers(client))} did)") from None
        yield client, f"a LocalCluster of {n} worker processes on 127.0.0.1, one compiled thread each"


def _warm(scenarios, seed):
    """On a worker: load the kernels each scenario needs (compiling them if no worker has yet)."""
    for sc in scenarios:
        simulate_metrics(sc, runs=[0], seed=seed)


def _probe(scenarios, seed):
    """On a worker: the seconds per run of each scenario, timed over a batch of about 50 ms, and the
    metric names."""
    costs, names = [], None
    for sc in scenarios:
        start = time.perf_counter()
        names = list(simulate_metrics(sc, runs=[0], seed=seed).per_run)
        count = int(min(200, math.ceil(0.05 / max(time.perf_counter() - start, 1e-6))))
        start = time.perf_counter()
        simulate_metrics(sc, runs=count, seed=seed)
        costs.append((time.perf_counter() - start) / count)
    return costs, names


def _warm_up(client, scenarios, seed, log):
    """Warm every worker, the first alone (it compiles what the kernel cache lacks, and workers on its
    machine then load that), then time runs on all at once, as they will run. Returns the probes.

    Each task asks for its worker but may run on another (``allow_other_workers``): a worker lost in the
    warm-up leaves its task to the others, and every wait is bounded (``_completed``)."""

    def on_each(fn, where, phase):
        futures = [client.submit(fn, scenarios, seed, workers=[a], allow_other_workers=True, pure=False) for a in where]
        return list(_completed(client, futures, phase, WARM_SECONDS))

    addresses = sorted(_workers(client))
    if not addresses:
        raise SweepError("the cluster has no worker left")
    log(f"warm-up: loading the kernels on {addresses[0]} (compiling them the first time: 20-100 s), then on the others")
    on_each(_warm, addresses[:1], "warm-up (the first worker)")
    on_each(_warm, sorted(_workers(client))[1:], "warm-up (the other workers)")
    return on_each(_probe, sorted(_workers(client)), "warm-up (timing runs)")


def _simulate_parts(work, seed):
    """On a worker: [(point, scenario, [(lo, hi), ...])] -> ([(point, lo, hi, {metric: values})], wall
    seconds, CPU seconds of the thread). Each point's ranges run as one batch; run i gives the same
    numbers in any batch.
    """
    out = []
    start, cpu = time.perf_counter(), time.thread_time()
    for point, sc, ranges in work:
        ids = np.concatenate([np.arange(lo, hi + 1) for lo, hi in ranges])
        per_run = simulate_metrics(sc, runs=ids, seed=seed).per_run
        first = 0
        for lo, hi in ranges:
            n = hi - lo + 1
            out.append((point, lo, hi, {m: np.asarray(v[first : first + n], dtype=float) for m, v in per_run.items()}))
            first += n
    return out, time.perf_counter() - start, time.thread_time() - cpu


def diverged(per_run):
    """Per run, True where it went non-finite: a metric of the run's path and commands outside
    ``MAY_BE_UNDEFINED`` has no value (the rule by which ``biotrack run`` fails a run). The plants'
    metrics (``PLANT_METRICS``) are left out: they have no value where a plant has no such quantity
    (the limited plant has no torque), and a plant that went non-finite takes the path with it.
    ``per_run``: metric name -> values (arrays or columns)."""
    flags = None
    for name, values in per_run.items():
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        flags = np.zeros(bad.shape, dtype=bool) if flags is None else flags
        if name not in MAY_BE_UNDEFINED and name not in PLANT_METRICS:
            flags |= bad
    return np.zeros(0, dtype=bool) if flags is None else flags


def _ranges(runs, chunk):
    """The parts of a point: inclusive run ranges of ``chunk`` runs (the last may be shorter)."""
    return [(lo, min(lo + chunk, runs) - 1) for lo in range(0, runs, chunk)]


def part_path(out, point, lo, hi, runs, points, format=None):
    """``DIR/parts/point-<id>/runs-<lo>-<hi>.parquet``, the numbers zero-padded so that names sort as
    numbers. The folders are not ``key=value`` (Hive) folders: every file holds its ``point`` column, and
    readers that take such folders for a partition (pandas, pyarrow, Dask, polars, DuckDB) would add a
    second ``point`` of another type. Format 1 wrote ``point=<id>/runs=<lo>-<hi>.parquet``."""
    width = len(str(runs - 1))
    if (format or FORMAT) == 1:
        return Path(out) / "parts" / f"point={point}" / f"runs={lo:0{width}d}-{hi:0{width}d}.parquet"
    return Path(out) / "parts" / f"point-{point:0{len(str(points - 1))}d}" / f"runs-{lo:0{width}d}-{hi:0{width}d}.parquet"


PART_GLOB = {1: "parts/point=*/runs=*.parquet", 2: "parts/point-*/runs-*.parquet"}
INCOMING = ".incoming"
"""The folder, beside ``parts``, of the parts being written (temporary names, renamed into ``parts``)."""


def _auto_chunk(runs, seconds_per_run):
    """Runs per part so that a part is at most about TASK_SECONDS of work, parts of equal size."""
    parts = max(1, math.ceil(runs * seconds_per_run / TASK_SECONDS))
    return math.ceil(runs / min(parts, runs))


def _tasks(todo, chunk, seconds_per_run, workers):
    """Parts grouped into tasks of about TASK_SECONDS, but at least four tasks a worker where there are
    parts enough (so the workers end together); a task's parts of one point run as one batch."""
    per_task = max(1, math.floor(TASK_SECONDS / max(chunk * seconds_per_run, 1e-9)))
    per_task = min(per_task, max(1, math.ceil(len(todo) / (4 * workers))))
    tasks = []
    for i in range(0, len(todo), per_task):
        by_point = {}
        for point, lo, hi in todo[i : i + per_task]:
            by_point.setdefault(point, []).append((lo, hi))
        tasks.append(list(by_point.items()))
    return tasks


def _fsync(path, directory=False):
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_whole(path, write, staging=None):
    """write(temporary path) in ``staging`` (default: beside path), flush it to the disk, rename it to
    path and flush the folder: the file is whole or absent, also after a power cut."""
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = path.parent if staging is None else staging
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{path.name}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        write(tmp)
        _fsync(tmp)
        os.replace(tmp, path)
        _fsync(path.parent, directory=True)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_part(path, point, lo, hi, columns):
    """(the part's table, None), or (None, why it cannot be taken as done): it must read whole (its pages'
    checksums too), with the sweep's columns and exactly the rows of its point and runs."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except Exception as exc:
        return None, f"it cannot be read ({type(exc).__name__}: {exc})"
    if table.column_names != columns:
        return None, f"its columns are not the sweep's ({', '.join(table.column_names[:6])}{', ...' if table.num_columns > 6 else ''})"
    runs = table.column("run").to_numpy()
    if not (np.array_equal(runs, np.arange(lo, hi + 1)) and np.all(table.column("point").to_numpy() == point)):
        return None, f"its rows are not point {point}'s runs {lo}-{hi} ({table.num_rows} rows)"
    return table, None


ARROW_TYPES = {"float": "float64", "int": "int64", "bool": "bool_", "str": "string", "json": "string"}


def _part_table(sweep, point, lo, hi, per_run, metrics):
    """The part's table: point, run, scenario, the swept keys, then every metric of the sweep (``metrics``,
    the same columns in every part; null where the point's scenario has no such metric)."""
    import pyarrow as pa

    n = hi - lo + 1
    p = sweep.points[point]
    columns = {
        "point": pa.array(np.full(n, point, dtype=np.int64)),
        "run": pa.array(np.arange(lo, hi + 1, dtype=np.int64)),
        "scenario": pa.array([p.scenario] * n, pa.string()),
    }
    for key in sweep.keys:
        kind, value = sweep.kinds[key], p.settings[key]
        columns[key] = pa.array([json.dumps(value) if kind == "json" else value] * n, getattr(pa, ARROW_TYPES[kind])())
    for name in metrics:
        columns[name] = pa.array(per_run[name], pa.float64()) if name in per_run else pa.nulls(n, pa.float64())
    return pa.table(columns)


def _columns(manifest):
    return ["point", "run", "scenario", *manifest["keys"], *manifest["metrics"]]


def _versions():
    out = {"biotrack": __version__, "python": sys.version.split()[0]}
    for name in ("numpy", "numba", "scipy", "pandas", "dask", "distributed", "pyarrow"):
        try:
            out[name] = importlib.import_module(name).__version__
        except ImportError:
            out[name] = None
    return out


MANIFEST = {"format": int, "name": str, "description": str, "digest": str, "scenarios": list, "runs": int, "seed": int, "chunk": int,
            "common": dict, "design": dict, "keys": list, "kinds": dict, "metrics": list, "points": list, "versions": dict}
"""The keys of a ``sweep.json`` and their JSON types."""


def read_manifest(out):
    """The ``sweep.json`` of a sweep folder, checked: a file that is not a biotrack sweep's manifest (not
    JSON, not a table, a key missing or of the wrong type) is refused naming the file and the key."""
    path = Path(out) / "sweep.json"
    if not path.is_file():
        raise ValueError(f"{out} is not a sweep folder (it has no sweep.json)")

    def refuse(why):
        raise ValueError(f"{path}: not a biotrack sweep's manifest: {why}")

    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, ValueError) as exc:
        refuse(f"not JSON ({exc})")
    if not isinstance(manifest, dict):
        refuse(f"a JSON {type(manifest).__name__} where a table (object) of the sweep's design is expected")
    for key, kind in MANIFEST.items():
        value = manifest.get(key)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            refuse(f"{key} is {'missing' if key not in manifest else f'{value!r}'}, where a JSON {kind.__name__} is expected")
    if manifest["format"] not in PART_GLOB:
        refuse(f"format {manifest['format']} is not one this biotrack reads ({', '.join(map(str, PART_GLOB))})")
    if not isinstance(manifest["versions"].get("biotrack"), str):
        refuse("versions.biotrack (the version that wrote it) is missing")
    if not (manifest["runs"] >= 1 and 1 <= manifest["chunk"] <= manifest["runs"]):
        refuse(f"runs {manifest['runs']} and chunk {manifest['chunk']}: chunk must be from 1 to runs")
    for i, p in enumerate(manifest["points"]):
        if not (isinstance(p, dict) and p.get("point") == i and p.get("scenario") in manifest["scenarios"] and isinstance(p.get("settings"), dict)):
            refuse(f"points[{i}] is not point {i} of a scenario of the sweep with its settings")
    if not all(isinstance(k, str) and k in manifest["kinds"] for k in manifest["keys"]):
        refuse("keys must each have a kind in kinds")
    return manifest


def check_out(out, resume=False, option="--out"):
    """Refuse an output folder before any work: a file, a folder whose parent is missing, a folder that
    cannot be written (tried, so that a read-only disk is caught for any user), or a folder that holds
    something else than a sweep (or a sweep without ``resume``). Returns the path."""
    from ..runtime.outputs import OutputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: a file, not a folder")
    where = out if out.is_dir() else out.resolve().parent
    if not where.is_dir():
        raise OutputError(f"{option} {out}: its parent folder {where} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=".biotrack-write-test-", dir=where)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot write in {where} ({exc.strerror or exc})") from None
    if (out / "sweep.json").is_file():
        if not resume:
            raise OutputError(f"{option} {out} already holds a sweep: add --resume to finish it, or choose another folder")
    elif out.is_dir() and any(out.iterdir()):
        raise OutputError(f"{option} {out} exists and is not an empty folder without a sweep: choose another folder")
    return out


def _existing(out, sweep, resume):
    """The manifest to resume from, or None for a new sweep; refuses a folder it must not write into."""
    check_out(out, resume)
    if not (out / "sweep.json").is_file():
        return None
    manifest = read_manifest(out)
    if manifest["digest"] != sweep.digest:
        raise ValueError(f"--resume: {out} was made from a different sweep (sweep file or scenarios changed: digest "
                         f"{manifest['digest'][:12]} there, {sweep.digest[:12]} here); choose another --out")
    if manifest["versions"]["biotrack"] != __version__:
        raise ValueError(f"--resume: {out} was written by biotrack {manifest['versions']['biotrack']}, this is {__version__}")
    if manifest["format"] != FORMAT:
        raise ValueError(f"--resume: {out} is in format {manifest['format']} (its parts named as {PART_GLOB[manifest['format']]}), "
                         f"this biotrack writes format {FORMAT}: load_results and sweep report read it; rerun it into another --out")
    return manifest


def _verify(out, manifest, sweep, log):
    """(the parts still to do, the points of the parts done with a run that went non-finite): every part
    present is read whole (``_part_problem``); one that cannot be taken as done is written again."""
    columns, chunk = _columns(manifest), manifest["chunk"]
    todo, failed, bad = [], set(), []
    metrics = manifest["metrics"]
    for p in sweep.points:
        for lo, hi in _ranges(sweep.runs, chunk):
            path = part_path(out, p.id, lo, hi, sweep.runs, len(sweep.points))
            if not path.is_file():
                todo.append((p.id, lo, hi))
                continue
            table, problem = _read_part(path, p.id, lo, hi, columns)
            if problem:
                bad.append(f"{path.relative_to(out)}: {problem}")
                todo.append((p.id, lo, hi))
            elif diverged({m: table.column(m).to_numpy(zero_copy_only=False) for m in metrics}).any():
                failed.add(p.id)
    for line in bad[:10]:
        log(f"warning: part {line}; it is written again")
    if len(bad) > 10:
        log(f"warning: {len(bad) - 10} more parts cannot be taken as done; they are written again")
    return todo, failed


@dataclass(frozen=True)
class SweepOutcome:
    """What ``run_sweep`` did; times in seconds. ``cluster`` is None when a resumed sweep had nothing
    left to do (and started none)."""

    out: Path
    cluster: str
    workers: int
    chunk: int
    seconds_per_run: float
    parts_total: int
    parts_skipped: int
    parts_written: int
    runs_written: int
    tasks: int
    start_seconds: float
    warm_up_seconds: float
    sweep_seconds: float
    worker_seconds: float
    worker_cpu_seconds: float
    client_cpu_seconds: float
    diverged_points: tuple = ()
    """The points (ids) of the parts written now with a run that went non-finite (``diverged``)."""

    @property
    def busy(self):
        """The share of the sweep's time the workers spent in their tasks."""
        return self.worker_seconds / (self.sweep_seconds * self.workers) if self.sweep_seconds else 0.0

    def __str__(self):
        if self.cluster is None:
            return f"nothing to do: the {self.parts_total} parts of {self.out} are all there, each read whole (no cluster started)"
        rate = f", {self.runs_written / self.sweep_seconds:.3g} runs/s" if self.runs_written else ""
        text = (f"{self.parts_written} parts written ({self.parts_skipped} already there) to {self.out} in "
                f"{self.sweep_seconds:.1f} s{rate}")
        return text + (f"; {_diverged_note(self.diverged_points)}" if self.diverged_points else "")


def _diverged_note(points):
    shown = ", ".join(map(str, points[:20])) + (", ..." if len(points) > 20 else "")
    return (f"warning: {len(points)} point(s) went non-finite in some run (point {shown}): flagged (diverged) "
            "and not ranked by the report")


def run_sweep(sweep, out=None, *, scheduler=None, workers=None, resume=False, progress=None, log=None, validating=None):
    """Run a sweep (a ``Sweep``, a shipped name or a file) into ``out`` and return a ``SweepOutcome``.

    ``scheduler`` ("tcp://host:port") runs it on that cluster, changing nothing there; else a
    LocalCluster of ``workers`` processes (default: one per core) on 127.0.0.1 runs it. ``resume``
    writes only the parts not there yet (each part there is read whole first: one that cannot be is
    written again), starts no cluster when none is missing, and refuses a folder made from another
    sweep. The output folder is checked before anything else (``check_out``); a sweep named by file is
    validated then, ``validating(done, total)`` called as its points are built. ``progress(done,
    total)`` is called as parts are written, ``log(text)`` with what happens. Points with a run that
    went non-finite are flagged (``SweepOutcome.diverged_points``, logged), not refused. Every wait on
    the cluster is bounded, and a worker lost at any point is survived (``_completed``).
    """
    require_extra("distributed", "pyarrow")
    if scheduler and workers:
        raise ValueError("--workers sizes the local cluster; with --scheduler the cluster's own workers run the sweep")
    if workers is not None and (not _is_int(workers) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if not isinstance(sweep, Sweep):
        check_out(Path(out or f"biotrack-sweep-{sweep_name(sweep)}"), resume)
        sweep = load_sweep(sweep, progress=validating)
    out = Path(out or f"biotrack-sweep-{sweep.name}")
    manifest = _existing(out, sweep, resume)
    log = log or (lambda text: None)
    failed = set()
    if manifest is not None:
        log(f"resume: reading each part in {out / 'parts'} whole")
        todo, failed = _verify(out, manifest, sweep, log)
        parts_total = len(sweep.points) * len(_ranges(sweep.runs, manifest["chunk"]))
        if not todo:
            if failed:
                log(_diverged_note(sorted(failed)))
            return SweepOutcome(out, None, 0, manifest["chunk"], math.nan, parts_total, parts_total, 0, 0, 0,
                                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, tuple(sorted(failed)))
    created = not out.exists()
    try:
        return _run(sweep, out, manifest, todo if manifest else None, failed, scheduler, workers, progress, log)
    except BaseException:
        if created and out.is_dir() and not any(out.glob(PART_GLOB[FORMAT])):  # nothing to resume: leave nothing behind
            shutil.rmtree(out, ignore_errors=True)
        raise


def _run(sweep, out, manifest, todo, failed, scheduler, workers, progress, log):
    started = time.perf_counter()
    with _cluster(scheduler, workers) as (client, description):
        start_seconds = time.perf_counter() - started
        _check_workers(client, log)
        firsts = [sweep.scenario(next(p.id for p in sweep.points if p.scenario == s)) for s in sweep.scenarios]
        probes = _warm_up(client, firsts, sweep.seed, log)
        warm_up_seconds = time.perf_counter() - started - start_seconds
        workers_now = len(_workers(client))
        log(f"cluster: {description}, ready in {start_seconds + warm_up_seconds:.1f} s "
            f"(start {start_seconds:.1f} s, kernels loaded and timed on every worker {warm_up_seconds:.1f} s)")
        seconds_per_run = max(float(np.median([p[0][i] for p in probes])) for i in range(len(firsts)))
        if manifest is None:
            chunk = sweep.chunk or _auto_chunk(sweep.runs, seconds_per_run)
            check_size(f"{sweep.name}", len(sweep.points), {}, None, sweep.runs, chunk)
            manifest = _manifest(sweep, chunk, probes[0][1], description, workers_now)
            out.mkdir(exist_ok=True)
            _write_whole(out / "sweep.json", lambda p: p.write_text(json.dumps(manifest, indent=1) + "\n"))
            todo = [(p.id, lo, hi) for p in sweep.points for lo, hi in _ranges(sweep.runs, chunk)]
        chunk = manifest["chunk"]
        shutil.rmtree(out / INCOMING, ignore_errors=True)  # parts left half-written by a sweep that was killed
        parts_total = len(sweep.points) * len(_ranges(sweep.runs, chunk))
        tasks = _tasks(todo, chunk, seconds_per_run, workers_now)
        log(f"sweep {sweep.name}: {len(sweep.points)} points x {sweep.runs} runs, seed {sweep.seed}; "
            f"{parts_total} parts of {chunk} runs ({parts_total - len(todo)} already there), {len(tasks)} tasks; "
            f"{seconds_per_run * 1e3:.3g} ms a run on a worker")
        sweep_started = time.perf_counter()
        done = runs_done = 0
        worker_seconds = worker_cpu_seconds = 0.0
        client_cpu = time.process_time()
        if progress:
            progress(done, len(todo))
        futures = [client.submit(_simulate_parts, [(i, sweep.scenario(i), r) for i, r in task], sweep.seed, pure=False)
                   for task in tasks]
        longest = max((sum(hi - lo + 1 for _, r in task for lo, hi in r) for task in tasks), default=0) * seconds_per_run
        for parts, seconds, cpu in _completed(client, futures, f"the sweep ({done} parts written, which stay: --resume finishes it)",
                                              STALL_SECONDS + 10 * longest):
            worker_seconds += seconds
            worker_cpu_seconds += cpu
            for point, lo, hi, per_run in parts:
                table = _part_table(sweep, point, lo, hi, per_run, manifest["metrics"])
                _write_whole(part_path(out, point, lo, hi, sweep.runs, len(sweep.points)), partial(_write_parquet, table), out / INCOMING)
                done += 1
                runs_done += hi - lo + 1
                if diverged(per_run).any():
                    failed.add(point)
            if progress:
                progress(done, len(todo))
        sweep_seconds = time.perf_counter() - sweep_started
        client_cpu = time.process_time() - client_cpu
    shutil.rmtree(out / INCOMING, ignore_errors=True)
    if failed:
        log(_diverged_note(sorted(failed)))
    return SweepOutcome(out, description, workers_now, chunk, seconds_per_run, parts_total, parts_total - len(todo),
                        done, runs_done, len(tasks), start_seconds, warm_up_seconds, sweep_seconds, worker_seconds,
                        worker_cpu_seconds, client_cpu, tuple(sorted(failed)))


def _write_parquet(table, path):
    import pyarrow.parquet as pq

    pq.write_table(table, path, write_page_checksum=True)


def _manifest(sweep, chunk, measured, cluster, workers):
    """The manifest; its metrics are every one a run may have (the plants' too: null in the parts of a
    plant without them), so that every part has the same columns."""
    metrics = list(dict.fromkeys([*measured, *METRICS, *PLANT_METRICS]))
    return {
        "format": FORMAT,
        "name": sweep.name,
        "description": sweep.description,
        "digest": sweep.digest,
        "scenarios": list(sweep.scenarios),
        "runs": sweep.runs,
        "seed": sweep.seed,
        "chunk": chunk,
        "chunk_from": "the sweep file" if sweep.chunk else f"sized to about {TASK_SECONDS:g} s of work a part",
        "common": sweep.common,
        "design": sweep.design,
        "keys": list(sweep.keys),
        "kinds": sweep.kinds,
        "metrics": metrics,
        "points": [{"point": p.id, "scenario": p.scenario, "settings": p.settings} for p in sweep.points],
        "versions": _versions(),
        "cluster": {"description": cluster, "workers": workers},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# ---- results -------------------------------------------------------------------------------------


def load_results(out):
    """Every row a sweep folder holds, as one pandas DataFrame sorted by point and run.

    Columns: ``point``, ``run``, ``scenario``, each swept key by its dotted name, each metric, and
    ``diverged``: True for a run that went non-finite (``diverged``; the sweep kept its numbers as they
    came, and its point is not ranked).
    """
    require_extra("pyarrow")
    import pyarrow.dataset as ds

    out = Path(out)
    manifest = read_manifest(out)
    pattern = PART_GLOB[manifest["format"]]
    files = sorted(out.glob(pattern))
    if not files:
        raise ValueError(f"{out} holds no results yet (no {pattern})")
    try:
        frame = ds.dataset([str(f) for f in files], format="parquet").to_table().to_pandas()
    except Exception as exc:  # a part damaged since: --resume writes it again
        raise ValueError(f"{out}: a part cannot be read ({type(exc).__name__}: {exc}); `biotrack sweep ... --resume` "
                         "reads every part and writes again those it cannot") from None
    frame = frame.sort_values(["point", "run"], kind="stable").reset_index(drop=True)
    twice = frame.duplicated(["point", "run"])
    if twice.any():
        point, run = frame.loc[twice.idxmax(), ["point", "run"]]
        raise ValueError(f"{out}: point {point} run {run} is in more than one part")
    metrics = [c for c in manifest["metrics"] if c in frame.columns]
    frame["diverged"] = diverged({m: frame[m] for m in metrics}) if metrics else np.zeros(len(frame), dtype=bool)
    return frame


# ---- the report ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepSummary:
    """A sweep folder summarised: per point the mean and 95% interval of every metric and the count of
    runs that went non-finite (``points``, ``diverged_runs``), the best point per scenario and metric
    with its paired margin over the runner-up (``best``), and the Pareto front of peak speed against
    steady tracking error (``pareto``), both among the points none of whose runs went non-finite."""

    manifest: dict
    results: object
    points: object
    best: object
    constant: dict
    pareto: object
    parts_present: int
    parts_expected: int

    @property
    def keys(self):
        return self.manifest["keys"]

    @property
    def complete(self):
        return self.parts_present == self.parts_expected

    @property
    def diverged(self):
        """The rows of ``points`` with a run that went non-finite: never ranked."""
        return self.points[self.points.diverged_runs > 0]

    @property
    def sound(self):
        """The rows of ``points`` none of whose runs went non-finite: the ones ranked."""
        return self.points[self.points.diverged_runs == 0]


def _point_table(manifest, results):
    import pandas as pd

    rows = []
    for point, group in results.groupby("point", sort=True):
        row = {"point": int(point), "scenario": group["scenario"].iat[0], **{k: group[k].iat[0] for k in manifest["keys"]}, "runs": len(group),
               "diverged_runs": int(group["diverged"].sum())}
        with np.errstate(invalid="ignore"):  # the spread of a diverged point's NaN: NaN
            summaries = Metrics({m: group[m].to_numpy() for m in manifest["metrics"]}).summary()
        for name, s in summaries.items():
            row[name] = s["mean"]
            row[f"{name}_ci_low"], row[f"{name}_ci_high"] = s["ci95"]
        rows.append(row)
    return pd.DataFrame(rows)


def _best_table(manifest, results, points):
    """Per scenario and metric the best point, among those none of whose runs went non-finite;
    ``margin`` is the paired mean by which it beats the runner-up over the same runs (common random
    numbers), with its 95% interval."""
    import pandas as pd

    rows, constant = [], {}
    for scenario, table in points[points.diverged_runs == 0].groupby("scenario", sort=False):
        for m in manifest["metrics"]:
            if table[m].isna().all():  # no value here: a plant's metric on a plant without that quantity
                continue
            if table[m].max() - table[m].min() <= 1e-9 * table[m].abs().max():  # rounding alone
                constant.setdefault(scenario, []).append(m)
                continue
            higher, nearer_zero = m in HIGHER_IS_BETTER, m in NEARER_ZERO_IS_BETTER
            key = table[m].abs() if nearer_zero else table[m]
            order = key.sort_values(ascending=not higher, kind="stable").index
            best = table.loc[order[0]]
            better = "higher" if higher else "nearer 0" if nearer_zero else "lower"
            row = {"scenario": scenario, "metric": m, "better": better, "point": int(best.point),
                   **{k: best[k] for k in manifest["keys"]}, "mean": best[m], "ci_low": best[f"{m}_ci_low"], "ci_high": best[f"{m}_ci_high"]}
            if len(order) > 1:
                runner = table.loc[order[1]]
                a = results.loc[results.point == best.point].set_index("run")[m]
                b = results.loc[results.point == runner.point].set_index("run")[m]
                if nearer_zero:
                    a, b = a.abs(), b.abs()
                shared = a.index.intersection(b.index)
                gap = (a[shared] - b[shared]) if higher else (b[shared] - a[shared])
                s = Metrics({"gap": gap.to_numpy()}).summary()["gap"]
                row.update(runner_up=int(runner.point), margin=s["mean"], margin_ci_low=s["ci95"][0], margin_ci_high=s["ci95"][1])
            rows.append(row)
    columns = ["scenario", "metric", "better", "point", *manifest["keys"], "mean", "ci_low", "ci_high",
               "runner_up", "margin", "margin_ci_low", "margin_ci_high"]
    return pd.DataFrame(rows, columns=columns), constant


def _pareto_table(manifest, points):
    """The points no other point of their scenario beats on both peak speed and steady tracking error
    (among those none of whose runs went non-finite)."""
    x_name, y_name = PARETO
    keep = []
    for _, table in points[points.diverged_runs == 0].groupby("scenario", sort=False):
        x, y = table[x_name].to_numpy(), table[y_name].to_numpy()
        front = [i for i in range(len(table)) if not np.any((x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i])))]
        keep.append(table.iloc[front].sort_values(x_name, kind="stable"))
    columns = ["scenario", "point", *manifest["keys"], x_name, f"{x_name}_ci_low", f"{x_name}_ci_high",
               y_name, f"{y_name}_ci_low", f"{y_name}_ci_high"]
    import pandas as pd

    if not keep:
        return pd.DataFrame(columns=columns)
    return pd.concat(keep)[columns].reset_index(drop=True)


def summarise(out):
    """The ``SweepSummary`` of a sweep folder (complete or not)."""
    out = Path(out)
    manifest = read_manifest(out)
    results = load_results(out)
    points = _point_table(manifest, results)
    best, constant = _best_table(manifest, results, points)
    expected = len(manifest["points"]) * len(_ranges(manifest["runs"], manifest["chunk"]))
    present = len(list(out.glob(PART_GLOB[manifest["format"]])))
    return SweepSummary(manifest, results, points, best, constant, _pareto_table(manifest, points), present, expected)


def _fmt(value, digits=4):
    if isinstance(value, (float, np.floating)):
        return f"{value:.{digits}g}"
    return str(value)


def _short_names(keys):
    """Swept keys as short as they stay distinct: controller.A -> A."""
    short = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if short.count(s) == 1 else k) for k, s in zip(keys, short)}


def _md_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _markdown(summary, figures):
    from ..analysis.metrics import UNITS

    m = summary.manifest
    keys, short = summary.keys, _short_names(summary.keys)
    design = []
    for kind, spec in m["design"].items():
        for key, value in spec.items():
            design.append(f"`{key}` = {value}" if kind == "grid" or key in ("n", "design_seed") else f"`{key}` in {value}")
    lines = [f"# Sweep {m['name']}", ""]
    if m["description"]:
        lines += [m["description"], ""]
    lines += [f"{len(m['points'])} points ({', '.join(m['scenarios'])}) x {m['runs']} runs, seed {m['seed']} for every point "
              f"(common random numbers); design: {'; '.join(design) or 'none'}"
              + (f"; every point also sets {', '.join(f'`{k}` = {v!r}' for k, v in m['common'].items())}" if m["common"] else "") + ".",
              "", f"Parts: {summary.parts_present} of {summary.parts_expected}"
              + ("." if summary.complete else " (incomplete: `biotrack sweep ... --resume` finishes it)."), ""]
    for scenario in m["scenarios"]:
        best = summary.best[summary.best.scenario == scenario]
        lines += [f"## {scenario}", "", "### Best settings per metric", "",
                  "The point with the best mean of each metric, its 95% interval over the runs, and the paired margin by "
                  "which it beats the runner-up over the same runs (a margin whose interval holds 0 is a tie).", ""]
        header = ["metric", "unit", "better", "point", *[short[k] for k in keys], "mean", "95% interval", "runner-up", "margin (95% interval)"]
        rows = []
        for _, r in best.iterrows():
            margin = f"{r['margin']:.3g} [{r['margin_ci_low']:.3g}, {r['margin_ci_high']:.3g}]" if "margin" in r and r["margin"] == r["margin"] else ""
            runner = int(r["runner_up"]) if "runner_up" in r and r["runner_up"] == r["runner_up"] else ""
            rows.append([r.metric, UNITS.get(r.metric, ""), r.better, int(r.point), *[r[k] for k in keys], r["mean"],
                         f"[{r.ci_low:.4g}, {r.ci_high:.4g}]", runner, margin])
        lines += [_md_table(header, rows), ""]
        if summary.constant.get(scenario):
            lines += [f"The same at every point: {', '.join(summary.constant[scenario])}.", ""]
        failed = summary.diverged[summary.diverged.scenario == scenario]
        if len(failed):
            lines += ["### Points that went non-finite (not ranked)", "",
                      f"{len(failed)} point(s) with runs whose simulation went non-finite (a metric with no value, as `biotrack run` "
                      "refuses a run): their rows are kept, flagged `diverged`, and they are left out of every ranking here.", ""]
            lines += [_md_table(["point", *[short[k] for k in keys], "runs that went non-finite"],
                                [[int(r.point), *[r[k] for k in keys], f"{int(r.diverged_runs)} of {int(r.runs)}"] for _, r in failed.iterrows()]), ""]
        front = summary.pareto[summary.pareto.scenario == scenario]
        lines += ["### Pareto front: peak speed against steady tracking error", "",
                  f"The {len(front)} points of {int((summary.sound.scenario == scenario).sum())} that no other point beats on both "
                  "(lower is better for each), by peak speed.", ""]
        header = ["point", *[short[k] for k in keys], "peak_speed (m/s)", "steady_tracking_rmse (m)"]
        rows = [[int(r.point), *[r[k] for k in keys], f"{r.peak_speed:.4g} [{r.peak_speed_ci_low:.4g}, {r.peak_speed_ci_high:.4g}]",
                 f"{r.steady_tracking_rmse:.4g} [{r.steady_tracking_rmse_ci_low:.4g}, {r.steady_tracking_rmse_ci_high:.4g}]"]
                for _, r in front.iterrows()]
        lines += [_md_table(header, rows), ""]
    lines += ["## Figures", "", *[f"![{f.stem}]({f.name})" for f in figures], ""]
    return "\n".join(lines)


def _pareto_figure(summary, path):
    from matplotlib.figure import Figure

    from ..analysis.metrics import UNITS
    from ..report.figures import label_points

    scenarios = summary.manifest["scenarios"]
    x_name, y_name = PARETO
    fig = Figure(figsize=(5 * len(scenarios), 4.2), layout="constrained")
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    for ax, scenario in zip(axes, scenarios):
        table = summary.sound[summary.sound.scenario == scenario]
        front = summary.pareto[summary.pareto.scenario == scenario]
        ax.scatter(table[x_name], table[y_name], s=10, color="0.6", label=f"all {len(table)} points")
        ax.plot(front[x_name], front[y_name], "o-", color="C3", ms=4, lw=1, drawstyle="steps-post", label=f"Pareto front ({len(front)})")
        ax.set_xlabel(f"{x_name} ({UNITS[x_name]})")
        ax.set_ylabel(f"{y_name} ({UNITS[y_name]})")
        ax.set_yscale("log")
        ax.set_title(scenario, fontsize=10)
        ax.legend(fontsize=7)
        if len(front) <= 20:
            label_points(ax, front[[x_name, y_name]].to_numpy(), [str(int(p)) for p in front.point], avoid=table[[x_name, y_name]].to_numpy())
    fig.suptitle(f"{summary.manifest['name']}: point means over {summary.manifest['runs']} runs", fontsize=10)
    fig.savefig(path, dpi=110)


def _sensitivity_figure(summary, metric, path):
    """The metric's point means against each swept key, a colour per scenario; the line is the mean
    over the other keys at each value (or in eight bins of equal count, for sampled keys). Points with a
    run that went non-finite are left out."""
    from matplotlib.figure import Figure

    from ..analysis.metrics import UNITS

    keys, kinds, scenarios = summary.keys, summary.manifest["kinds"], summary.manifest["scenarios"]
    points = summary.sound
    cols = min(len(keys), 3)
    rows = math.ceil(len(keys) / cols)
    fig = Figure(figsize=(4 * cols, 3.1 * rows + 0.4), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, key in zip(axes, keys):
        numeric = kinds[key] in ("int", "float")
        labels = sorted(points[key].unique(), key=str) if not numeric else None
        for i, scenario in enumerate(scenarios):
            table = points[points.scenario == scenario]
            x = table[key].to_numpy(dtype=float) if numeric else np.array([labels.index(v) for v in table[key]], dtype=float)
            y = table[metric].to_numpy()
            ax.scatter(x, y, s=8, alpha=0.45, color=f"C{i}", label=scenario if len(scenarios) > 1 else None)
            values = np.unique(x)
            if values.size <= 12:
                centres, means = values, [y[x == v].mean() for v in values]
            else:
                bins = np.array_split(np.argsort(x, kind="stable"), 8)
                centres, means = [x[b].mean() for b in bins], [y[b].mean() for b in bins]
            ax.plot(centres, means, "-", color=f"C{i}", lw=1.5)
        if numeric and points[key].min() > 0 and points[key].max() >= 100 * points[key].min():
            ax.set_xscale("log")  # keys over decades, such as noise variances
        positive = points[metric].to_numpy()
        if positive.min() > 0 and positive.max() > 20 * positive.min():
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(labels)), [str(v) for v in labels], fontsize=7)
        ax.set_xlabel(key)
        ax.set_ylabel(f"{metric} ({UNITS.get(metric, '')})", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(keys):]:
        ax.set_visible(False)
    if len(scenarios) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"{summary.manifest['name']}: {metric} (mean over {summary.manifest['runs']} runs per point) against each swept key",
                 fontsize=10)
    fig.savefig(path, dpi=110)


def write_report(out):
    """Write ``out/report/``: ``report.md``, ``points.csv``, ``best.csv``, ``pareto.csv``, ``pareto.png`` and a
    ``sensitivity-<metric>.png`` for each metric that changes over the design. The folder is replaced
    whole. Returns the ``SweepSummary`` and the paths written."""
    out = Path(out)
    read_manifest(out)
    check_out(out, resume=True, option="sweep report")
    summary = summarise(out)
    tmp = out / f".report-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        summary.points.to_csv(tmp / "points.csv", index=False)
        summary.best.to_csv(tmp / "best.csv", index=False)
        summary.pareto.to_csv(tmp / "pareto.csv", index=False)
        figures = [tmp / "pareto.png"]
        _pareto_figure(summary, figures[0])
        if summary.keys:
            for metric in dict.fromkeys(summary.best.metric):
                figures.append(tmp / f"sensitivity-{metric}.png")
                _sensitivity_figure(summary, metric, figures[-1])
        (tmp / "report.md").write_text(_markdown(summary, figures))
        final = out / "report"
        old = out / f".report-old-{uuid.uuid4().hex[:8]}"
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary, sorted(final.iterdir())


def console_tables(summary, metrics=("steady_tracking_rmse", "tracking_rmse", "peak_speed", "command_roughness", "chattering", "estimation_rmse")):
    """Rich tables for the terminal (80 columns): per scenario the best point of the headline metrics,
    the Pareto front, and the settings of the best points."""
    from rich import box
    from rich.table import Table

    keys, short = summary.keys, _short_names(summary.keys)

    def table(title, columns):
        t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
        for i, col in enumerate(columns):
            t.add_column(col, justify="left" if i == 0 and col != "point" else "right", no_wrap=True)
        return t

    tables = []
    for scenario in summary.manifest["scenarios"]:
        best = summary.best[(summary.best.scenario == scenario) & summary.best.metric.isin(metrics)]
        t = table(f"{scenario}: best point per metric, {summary.manifest['runs']} runs a point",
                  ("metric", "mean", "95% interval", "point", "ahead by"))
        for _, r in best.iterrows():
            margin = ""
            if r.get("margin") == r.get("margin"):  # not NaN: there is a runner-up
                margin = f"{r['margin']:.2g} ± {(r['margin_ci_high'] - r['margin_ci_low']) / 2:.1g}"
            t.add_row(r.metric, f"{r['mean']:.3g}", f"[{r.ci_low:.3g}, {r.ci_high:.3g}]", str(int(r.point)), margin)
        tables.append(t)
        front = summary.pareto[summary.pareto.scenario == scenario]
        t = table(f"{scenario}: Pareto front, peak speed against steady tracking error",
                  ("point", "peak m/s", "steady m", *[short[k] for k in keys]))
        for _, r in front.iterrows():
            t.add_row(str(int(r.point)), f"{r.peak_speed:.3g}", f"{r.steady_tracking_rmse:.3g}", *[_fmt(r[k], 3) for k in keys])
        tables.append(t)
        failed = summary.diverged[summary.diverged.scenario == scenario]
        if len(failed):
            t = table(f"{scenario}: points that went non-finite (not ranked)", ("point", "runs", *[short[k] for k in keys]))
            for _, r in failed.iterrows():
                t.add_row(str(int(r.point)), f"{int(r.diverged_runs)} of {int(r.runs)}", *[_fmt(r[k], 3) for k in keys])
            tables.append(t)
        named = sorted(set(best.point))
        if keys and named:
            t = table(f"{scenario}: settings of the best points", ("point", *[short[k] for k in keys]))
            for _, r in summary.points[summary.points.point.isin(named)].iterrows():
                t.add_row(str(int(r.point)), *[_fmt(r[k]) for k in keys])
            tables.append(t)
    return tables
