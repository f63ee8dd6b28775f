"""Comparisons: controllers x filters x scenarios x seeds, summarised as tables, ranks and figures.

A *suite* is data (a TOML file; ``biotrack/suites/standard.toml`` ships): paths (a shipped scenario or
file, plus dotted overrides), conditions (more overrides, e.g. noise or a disturbance, and optionally
the filters that make sense there), controllers (a name and overrides) and filters (filter types; left
out, every type a scenario can name, ``FilterConfig.TYPES``, so new filters join by themselves). Every
cell, path x condition x controller x filter, is one scenario, built and validated before anything
runs, and simulated for the same runs and seed: all cells see the same noise draws (common random
numbers), so their differences are the components', not the luck of the draw.

``run_suite`` returns a ``Comparison``: per-run metrics of every cell, the mean and 95% interval
(Student t) of each metric, the rank of each controller-filter pair per scenario, and ``save`` writes
``summary.csv``, ``runs.csv``, ``table.md`` and figures.
"""

import dataclasses
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.metrics import METRICS, UNITS, floor
from ..control import check_controller
from ..runtime import interrupts
from ..runtime.progress import progress_bar
from ..scenario import DEFAULT_SEED, FilterConfig, Scenario, apply_overrides, load_scenario, read_document, shipped_names

SUITE_KEYS = ("name", "description", "runs", "seed", "metrics", "rank_by", "headline", "filters", "common", "controller", "path", "condition")


@dataclass(frozen=True)
class Variant:
    """A named set of dotted overrides: a controller, a path (with its base scenario) or a condition."""

    name: str
    overrides: dict = field(default_factory=dict)
    scenario: str = ""
    filters: tuple = ()
    component: object = None  # a controller object of your own, used instead of the scenario's


@dataclass(frozen=True)
class Cell:
    """One scenario of a suite: ``path``-``condition`` run by ``controller`` with ``filter``."""

    path: str
    condition: str
    controller: str
    filter: str
    scenario: Scenario
    component: object = None

    @property
    def scenario_name(self):
        return f"{self.path}-{self.condition}"


def _fail(source, message):
    raise ValueError(f"suite {source}: {message}")


def _variants(source, doc, key, *, needs_scenario=False, may_filter=False):
    entries = doc.get(key, [])
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        _fail(source, f"{key} must be a non-empty array of tables ([[{key}]])")
    allowed = {"name", "set"} | ({"scenario"} if needs_scenario else set()) | ({"filters"} if may_filter else set())
    out, names = [], set()
    for i, entry in enumerate(entries):
        unknown = set(entry) - allowed
        if unknown:
            _fail(source, f"{key}[{i}].{sorted(unknown)[0]} is not a known key (known: {', '.join(sorted(allowed))})")
        name = entry.get("name")
        if not isinstance(name, str) or not name:
            _fail(source, f"{key}[{i}].name must be a non-empty string")
        if name in names:
            _fail(source, f"{key} names must be unique, {name!r} appears twice")
        names.add(name)
        overrides = entry.get("set", {})
        if not isinstance(overrides, dict):
            _fail(source, f"{key}[{i}].set must be a table of dotted keys")
        scenario = entry.get("scenario", "")
        if needs_scenario and (not isinstance(scenario, str) or not scenario):
            _fail(source, f"{key}[{i}].scenario must name a shipped scenario or a file")
        filters = tuple(entry.get("filters", ()))
        for f in filters:
            if f not in FilterConfig.TYPES:
                _fail(source, f"{key}[{i}].filters: {f!r} is not a filter type ({', '.join(FilterConfig.TYPES)})")
        out.append(Variant(name, overrides, scenario, filters))
    return tuple(out)


@dataclass(frozen=True)
class Suite:
    """A validated suite; ``cells()`` gives every scenario it runs."""

    name: str
    runs: int
    seed: int
    metrics: tuple
    rank_by: str
    headline: tuple
    filters: tuple
    common: dict
    controllers: tuple
    paths: tuple
    conditions: tuple
    description: str = ""

    @classmethod
    def from_dict(cls, doc, source="<dict>"):
        if not isinstance(doc, dict):
            _fail(source, "a suite must be a table")
        for key in doc:
            if key not in SUITE_KEYS:
                _fail(source, f"{key} is not a known key (known: {', '.join(SUITE_KEYS)})")
        runs, seed = doc.get("runs", 10), doc.get("seed", DEFAULT_SEED)
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            _fail(source, f"runs must be an integer >= 1, got {runs!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            _fail(source, f"seed must be an integer >= 0, got {seed!r}")
        metrics = tuple(doc.get("metrics", ("tracking_rmse", "final_error", "peak_speed", "command_roughness", "chattering", "estimation_rmse")))
        for m in metrics:
            if m not in METRICS:
                _fail(source, f"metrics: {m!r} is not a metric ({', '.join(METRICS)})")
        rank_by = doc.get("rank_by", metrics[0] if metrics else "tracking_rmse")
        if rank_by not in metrics:
            _fail(source, f"rank_by must be one of the suite's metrics, got {rank_by!r}")
        headline = tuple(doc.get("headline", (rank_by,)))
        for m in headline:
            if m not in metrics:
                _fail(source, f"headline: {m!r} is not one of the suite's metrics")
        filters = tuple(doc.get("filters", ())) or FilterConfig.TYPES
        for f in filters:
            if f not in FilterConfig.TYPES:
                _fail(source, f"filters: {f!r} is not a filter type ({', '.join(FilterConfig.TYPES)})")
        common = doc.get("common", {})
        if not isinstance(common, dict):
            _fail(source, "common must be a table of dotted keys")
        suite = cls(
            name=str(doc.get("name", "suite")),
            description=str(doc.get("description", "")),
            runs=runs,
            seed=seed,
            metrics=metrics,
            rank_by=rank_by,
            headline=headline,
            filters=filters,
            common=common,
            controllers=_variants(source, doc, "controller"),
            paths=_variants(source, doc, "path", needs_scenario=True),
            conditions=_variants(source, doc, "condition", may_filter=True),
        )
        try:
            suite.cells()  # every scenario is built, so a bad key fails here, before anything runs
        except ValueError as exc:
            _fail(source, str(exc))
        return suite

    def cells(self, overrides=None):
        """Every cell, path-major; ``overrides`` (dotted keys) apply last, to every scenario."""
        out = []
        for path in self.paths:
            base = load_scenario(path.scenario).to_dict()
            doc = apply_overrides(apply_overrides(base, self.common), path.overrides)
            doc["name"] = path.name
            for condition in self.conditions:
                filters = [f for f in self.filters if not condition.filters or f in condition.filters]
                cond_doc = apply_overrides(doc, condition.overrides)
                for controller in self.controllers:
                    ctl_doc = apply_overrides(cond_doc, controller.overrides)
                    for filter_type in filters:
                        final = apply_overrides(ctl_doc, {"filter.type": filter_type, **(overrides or {})})
                        final["name"] = f"{path.name}-{condition.name}"
                        where = f"{path.name}-{condition.name}, {controller.name}, filter {filter_type}"
                        set_here = (*self.common, *path.overrides, *condition.overrides, *controller.overrides, "filter.type", *(overrides or {}))
                        sc = Scenario.from_dict(final, source=repr(where), overridden=set_here)  # a suite's cells switch laws and filters
                        out.append(Cell(path.name, condition.name, controller.name, filter_type, sc, controller.component))
        return out

    def subset(self, paths=None, controllers=None, conditions=None, filters=None):
        """This suite narrowed to the named paths, controllers, conditions and filters (None: all)."""

        def keep(kind, have, names):
            if names is None:
                return have
            known = [v.name if isinstance(v, Variant) else v for v in have]
            for n in names:
                if n not in known:
                    raise ValueError(f"suite {self.name!r}: no {kind} named {n!r} (there are {', '.join(known)})")
            return tuple(v for v, k in zip(have, known) if k in names)

        return dataclasses.replace(
            self,
            paths=keep("path", self.paths, paths),
            controllers=keep("controller", self.controllers, controllers),
            conditions=keep("condition", self.conditions, conditions),
            filters=keep("filter", self.filters, filters),
        )

    def with_controllers(self, controllers):
        """This suite with controllers of your own added, ``{name: controller object}`` (checked first)."""
        taken = {c.name for c in self.controllers}
        added = []
        for name, controller in controllers.items():
            if name in taken:
                raise ValueError(f"suite {self.name!r}: a controller named {name!r} is there already")
            added.append(Variant(name, component=check_controller(controller)))
        return dataclasses.replace(self, controllers=self.controllers + tuple(added))


def shipped_suites():
    return shipped_names("suites")


def load_suite(name_or_path="standard"):
    """A shipped suite by name (``shipped_suites()``) or a TOML file by path."""
    source, doc = read_document("suites", "suite", name_or_path)
    return Suite.from_dict(doc, source=source)


# ---- running -------------------------------------------------------------------------------------


def _run_cell(doc, run_ids, seed, metrics, component=None):
    """Simulate runs of one cell (a scenario document, so that it crosses process boundaries as data).

    Returns the per-run metrics and, when run 0 is among them, its true path, the reference and w.
    """
    from ..sim.simulation import simulate

    result = simulate(Scenario.from_dict(doc), runs=list(run_ids), seed=seed, controller=component)
    per_run = result.metrics().per_run
    first = (result.true_pose[0], result.reference, result.w[0]) if run_ids[0] == 0 else None
    return {m: per_run[m] for m in metrics}, first


def _tasks(cells, runs):
    """(cell, run ids) to simulate: MPC cells run by run (each is slow and a run equals itself in any
    batch), the others as one batch; the slowest first, so that a pool ends together."""
    slow = [(i, [r]) for i, c in enumerate(cells) if c.scenario.controller.type == "mpc" for r in range(runs)]
    fast = [(i, list(range(runs))) for i, c in enumerate(cells) if c.scenario.controller.type != "mpc"]
    return slow + fast


def run_suite(suite, runs=None, seed=None, overrides=None, jobs=None, progress=None, controllers=None, *, paths=None,
              conditions=None, filters=None, only_controllers=None):
    """Run every cell of a suite (a ``Suite`` or a name/path) for ``runs`` runs from ``seed``.

    ``paths``, ``conditions``, ``filters`` and ``only_controllers`` (names) narrow the suite as
    ``biotrack compare --path/--condition/--filter/--controller`` do; ``controllers`` adds controllers
    of your own, ``{name: controller object}``, next to the suite's. ``jobs`` processes share the work
    (None, the default: one per core, as the command line does, or this process alone when the suite
    has controllers of your own, which a spawned process could not import from a notebook; 1: this
    process). ``progress`` is True
    for a progress bar on stderr, or a function called with each cell as it finishes. The numbers do
    not depend on ``jobs`` or on the order the work finishes in. One run gives means without intervals.
    """
    suite = suite if isinstance(suite, Suite) else load_suite(suite)
    suite = suite.subset(paths, only_controllers, conditions, filters)
    if controllers:
        suite = suite.with_controllers(controllers)
    runs = suite.runs if runs is None else runs
    seed = suite.seed if seed is None else seed
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs must be an integer >= 1 or None (one per core), got {jobs!r}")
    try:
        cells = suite.cells(overrides)
    except ValueError as exc:
        raise ValueError(f"suite {suite.name!r}: {exc}") from None
    docs = [c.scenario.to_dict() for c in cells]
    parts = [dict() for _ in cells]  # cell -> {first run id: outcome}

    tasks = _tasks(cells, runs)
    if jobs is None:  # one process per core; controllers of your own stay in this one (a spawned process would
        jobs = 1 if any(c.component is not None for c in cells) else (os.cpu_count() or 1)  # have to import them)
    jobs = min(jobs, len(tasks))
    expected = Counter(i for i, _ in tasks)

    with progress_bar(progress, f"{suite.name}: {len(cells)} cells x {runs} runs", len(cells)) as done:

        def collect(task, outcome):
            i, ids = task
            parts[i][ids[0]] = outcome
            if len(parts[i]) == expected[i]:
                done(cells[i])

        if jobs <= 1:
            for task in tasks:
                interrupts.check()
                collect(task, _run_cell(docs[task[0]], task[1], seed, suite.metrics, cells[task[0]].component))
        else:  # spawned workers: the same on Linux, macOS and Windows (no state inherited by fork)
            argsets = [(docs[i], ids, seed, suite.metrics, cells[i].component) for i, ids in tasks]
            interrupts.run_in_processes(_run_cell, argsets, jobs, lambda index, future: collect(tasks[index], future.result()))
    per_run, first = [], []
    for chunks in parts:
        ordered = [chunks[k] for k in sorted(chunks)]
        per_run.append({m: np.concatenate([o[0][m] for o in ordered]) for m in suite.metrics})
        first.append(ordered[0][1])
    return Comparison(suite, runs, seed, tuple(cells), tuple(per_run), tuple(f[0] for f in first),
                      tuple(f[1] for f in first), tuple(f[2] for f in first))


def interval95(values, lower=None):
    """Mean and the 95% Student-t interval of the mean of a sample, clipped from below at ``lower`` (0 for
    a metric that cannot be negative, ``metrics.floor``); NaN bounds for a single run."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    n, mean = values.size, float(np.mean(values))
    if n < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))
    return mean, mean - half if lower is None else max(mean - half, lower), mean + half


# ---- results -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """The outcome of a suite: per cell, per-run metrics and run 0's path and turn rate (for figures)."""

    suite: Suite
    runs: int
    seed: int
    cells: tuple
    per_run: tuple
    first_pose: tuple
    reference: tuple
    first_w: tuple

    def summary(self):
        """One row per cell: scenario, path, condition, controller, filter, and per metric mean, ci_low,
        ci_high; ``rank`` orders the controller-filter pairs of each scenario by the suite's rank_by."""
        import pandas as pd

        rows = []
        for cell, metrics in zip(self.cells, self.per_run):
            row = {"scenario": cell.scenario_name, "path": cell.path, "condition": cell.condition,
                   "controller": cell.controller, "filter": cell.filter, "runs": self.runs}
            for name in self.suite.metrics:
                row[name], row[f"{name}_ci_low"], row[f"{name}_ci_high"] = interval95(metrics[name], floor(name))
            rows.append(row)
        df = pd.DataFrame(rows)
        df["rank"] = df.groupby("scenario")[self.suite.rank_by].rank(method="min").astype(int)
        return df

    def runs_table(self):
        """One row per cell and run, a column per metric."""
        import pandas as pd

        frames = []
        for cell, metrics in zip(self.cells, self.per_run):
            frame = pd.DataFrame({m: metrics[m] for m in self.suite.metrics})
            frame.insert(0, "run", np.arange(self.runs))
            for i, (key, value) in enumerate((("scenario", cell.scenario_name), ("controller", cell.controller), ("filter", cell.filter))):
                frame.insert(i, key, value)
            frames.append(frame)
        return pd.concat(frames, ignore_index=True)

    def mean_ranks(self):
        """Mean rank of each controller-filter pair over the paths, per condition (rows in suite order)."""
        df = self.summary()
        table = df.pivot_table(index=["controller", "filter"], columns="condition", values="rank", aggfunc="mean")
        order = [(c.name, f) for c in self.suite.controllers for f in self.suite.filters if (c.name, f) in table.index]
        return table.reindex(order)[[c.name for c in self.suite.conditions]]

    def best_per_controller(self):
        """Per scenario and controller, the lowest mean of rank_by over the filters, and that filter."""
        df = self.summary()
        best = df.loc[df.groupby(["scenario", "controller"])[self.suite.rank_by].idxmin()]
        return best.set_index(["scenario", "controller"])[[self.suite.rank_by, "filter"]]

    def headline_markdown(self):
        """Per controller-filter pair and condition, averaged over the paths: the rank and the headline
        metrics (the table the README quotes)."""
        s = self.suite
        df = self.summary()
        ranks = self.mean_ranks()
        means = {m: df.pivot_table(index=["controller", "filter"], columns="condition", values=m, aggfunc="mean") for m in s.headline}
        what = " / ".join(["rank", *(f"{m} ({UNITS[m]})" for m in s.headline)])
        lines = [f"## Per condition, over the paths: mean {what}", "", _md_row(["controller", "filter", *ranks.columns]), _md_rule(2 + len(ranks.columns))]
        for pair, row in ranks.iterrows():
            cells = [" / ".join([f"{row[c]:.1f}", *(f"{means[m].loc[pair, c]:.3g}" for m in s.headline)]) if np.isfinite(row[c]) else "–" for c in ranks.columns]
            lines.append(_md_row([*pair, *cells]))
        return lines

    def to_markdown(self):
        """The tables as Markdown: mean ranks, the best of each controller per scenario, every scenario."""
        s = self.suite
        key, unit = s.rank_by, UNITS[s.rank_by]
        lines = [f"# Comparison: suite {s.name}", "",
                 f"{len(self.cells)} cells ({len(s.paths)} paths x {len(s.conditions)} conditions x {len(s.controllers)} controllers "
                 f"x filters {', '.join(s.filters)}), {self.runs} runs each, seed {self.seed} (every cell sees the same noise draws). "
                 f"Ranks order the controller-filter pairs of each scenario by mean {key} (1 = lowest); intervals are 95% "
                 "Student-t intervals of the mean.", ""]
        lines += self.headline_markdown()
        best = self.best_per_controller()
        scenarios = list(dict.fromkeys(c.scenario_name for c in self.cells))
        controllers = [c.name for c in s.controllers]
        lines += ["", f"## {key} ({unit}): the best of each controller over the filters", "",
                  _md_row(["scenario", *controllers]), _md_rule(1 + len(controllers))]
        for name in scenarios:
            cells = []
            for controller in controllers:
                value, filt = best.loc[(name, controller)]
                cells.append(f"{value:.3g} ({filt})")
            lines.append(_md_row([name, *cells]))
        df = self.summary()
        for name in scenarios:
            part = df[df.scenario == name].sort_values(["rank", "controller", "filter"])
            lines += ["", f"## {name}", "", _md_row(["rank", "controller", "filter", *(f"{m} ({UNITS[m]})" for m in s.metrics)]),
                      _md_rule(3 + len(s.metrics))]
            for _, row in part.iterrows():
                values = [f"{row[m]:.4g} [{row[m + '_ci_low']:.3g}, {row[m + '_ci_high']:.3g}]" for m in s.metrics]
                lines.append(_md_row([str(row["rank"]), row.controller, row["filter"], *values]))
        return "\n".join(lines) + "\n"

    def save(self, out, figures=True, force=False):
        """Write summary.csv, runs.csv, table.md and (optionally) the figures into folder ``out``; returns
        the paths. The files are made in a folder beside ``out`` that takes its place when complete
        (``biotrack.runtime.outputs.staged_folder``): ``out`` holds the previous comparison or this one, never a
        mix. A folder that is not a previous comparison is written into only with ``force``."""
        from ..runtime.outputs import check_folder, staged_folder

        out = Path(out)
        out.resolve().parent.mkdir(parents=True, exist_ok=True)
        check_folder(out, "out", "comparison", force)
        with staged_folder(out, "comparison", force) as stage:
            names = ["summary.csv", "runs.csv", "table.md"]
            self.summary().to_csv(stage / names[0], index=False, float_format="%.6g")
            self.runs_table().to_csv(stage / names[1], index=False, float_format="%.6g")
            (stage / names[2]).write_text(self.to_markdown(), encoding="utf-8")
            if figures:
                from ..report.comparison_figures import draw

                names += [p.name for p in draw(self, stage)]
        return [out / name for name in names]


def _md_row(cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _md_rule(n):
    return "|" + "---|" * n
