"""What the command line prints for a person: tables that keep every number at 80 columns, the progress
of ``biotrack reproduce`` and its summary, the future-work findings as tables, and a line while the
kernels compile on first use. Programs read ``--json`` instead (``biotrack run --json``)."""

import contextlib
import logging
import math
import time

from rich import box
from rich.console import Console, Group
from rich.padding import Padding
from rich.progress import BarColumn, Progress, SpinnerColumn, TaskProgressColumn, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from ..runtime.progress import remaining_column
from . import Progress as ProgressHooks

# Rough cost of one simulation in units of one noise-free control step, for an even progress bar:
# the loop's per-step overhead plus each run's share, which is dearer with a filter (7 sigma points).
_PER_RUN = {"none": 0.01, "ekf": 0.05, "ukf": 0.25}


def _cost(simulation, runs):
    sc = simulation.build()
    return sc.steps * (1.0 + simulation.runs(runs) * _PER_RUN.get(sc.filter.type, 0.25))


class RichProgress(ProgressHooks):
    """Two bars: the simulations (weighted by their expected cost) and the figures."""

    def __init__(self, runs, console=None):
        self.runs = runs
        self.console = console or Console(stderr=True)
        self.bar = Progress(SpinnerColumn(), TextColumn("[bold]{task.fields[stage]:<11}"), BarColumn(),
                            TaskProgressColumn(), TextColumn("{task.fields[count]}"), TimeElapsedColumn(),
                            remaining_column(), TextColumn("{task.description}"), console=self.console)
        self.costs, self.done, self.failed = {}, 0, 0

    def __enter__(self):
        self.bar.start()
        return self

    def __exit__(self, *exc):
        self.bar.stop()

    def simulations(self, simulations):
        self.costs = {s.key: _cost(s, self.runs) for s in simulations}
        self.total = len(simulations)
        self.sim_task = self.bar.add_task("", total=sum(self.costs.values()), stage="simulations", count=f"0/{self.total}")

    def simulation_started(self, simulation):
        self.bar.update(self.sim_task, description=simulation.key)

    def simulation_done(self, outcome):
        self.done += 1
        if not outcome.ok:
            self.failed += 1
            self.console.print(f"[red]failed[/red] {outcome.simulation.key}: {outcome.error}")
        self.bar.update(self.sim_task, advance=self.costs[outcome.simulation.key], count=f"{self.done}/{self.total}",
                        description="" if self.done == self.total else outcome.simulation.key)

    def figures(self, names):
        self.figure_total, self.figure_done_count = len(names), 0
        self.fig_task = self.bar.add_task("", total=max(len(names), 1), stage="figures", count=f"0/{len(names)}")

    def figure_done(self, name, error=""):
        self.figure_done_count += 1
        if error:
            self.console.print(f"[red]figure {name} failed[/red]: {error}")
        self.bar.update(self.fig_task, advance=1, description=name, count=f"{self.figure_done_count}/{self.figure_total}")


_STYLE = {"confirmed": "green", "confirmed with a correction": "yellow", "not confirmed": "red"}


def summary_table(report, builders, seconds):
    """Per section: its title, its simulations (ran / failed), its verdict and the numbers behind it,
    each section a block of its own (the numbers wrap under it, so nothing is cut at 80 columns)."""
    title = Text(f"biotrack reproduce: seed {report.config.seed}, {report.config.runs} Monte Carlo runs, {seconds:.1f} s",
                 style="bold")
    blocks = [title]
    for builder, section in zip(builders, report.sections):
        keys = {s.key for s in builder.simulations(report.config)}
        failed = sum(1 for k in keys if not report.outcomes[k].ok)
        sims = f"{len(keys) - failed}/{len(keys)} simulations ran" + (f", [red]{failed} failed[/red]" if failed else "")
        if section.error:
            verdict, numbers = "[red]not built[/red]", section.error
        elif section.verdict:
            verdict, numbers = f"[{_STYLE[section.verdict.verdict]}]{section.verdict.verdict}[/]", section.verdict.because
        else:
            verdict, numbers = "–", ""
        blocks.append(Text.from_markup(f"\n[bold]{section.title}[/bold]\n  verdict: {verdict} ({sims})"))
        if numbers:
            blocks.append(Padding(Text(numbers, style="dim" if not section.error else ""), (0, 0, 0, 2)))
    return Group(*blocks)


# ---- tables for the command line -----------------------------------------------------------------------


def number(x, digits=4):
    """A number in ``digits`` significant digits ("–" where there is none: a single run's interval)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if float(x).is_integer() and abs(x) < 1e9:  # counts stay whole: 1001, not 1e+03
        return str(int(x))
    return f"{x:.{digits}g}"


def interval(lo, hi, digits=3):
    """"[lo, hi]" in the fewest digits (from ``digits`` up to 6) that tell the two bounds apart."""
    for d in range(digits, 7):
        a, b = number(lo, d), number(hi, d)
        if a != b:
            break
    return f"[{a}, {b}]"


def table(title, columns, numeric=(), whole=()):
    """A table that fits 80 columns: light rules, no side borders, numeric columns right-aligned, the
    ``whole`` columns never broken, other cells wrapped (never cut) when the terminal is narrower still;
    its title on one line where it fits in 80."""
    t = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False, show_edge=False, title_justify="left",  # no edge: 2 columns more
              min_width=min(len(title), 80))  # as wide as its title: a narrow table would wrap the title into a column
    for col in columns:
        t.add_column(col, justify="right" if col in numeric else "left", overflow="fold", no_wrap=col in whole)
    return t


def metrics_table(title, metrics):
    """Per metric: mean, std and the 95% interval of the mean over the runs, and its unit."""
    from ..analysis.metrics import UNITS

    t = table(title, ("metric", "mean", "std", "95% interval", "unit"), numeric=("mean", "std", "95% interval"),
              whole=("metric", "mean", "std", "95% interval", "unit"))
    for name, s in metrics.summary().items():
        ci = "–" if s["ci95"] is None else interval(*s["ci95"])
        t.add_row(name, number(s["mean"]), number(s["std"], 2), ci, UNITS.get(name, ""))
    return t


def future_work_tables(findings):
    """The future-work findings as tables: per study and scenario the arms' means and the half-widths of
    their 95% intervals (a metric per column, "± half" under the mean; the Markdown, ``--markdown``, gives
    the bounds) and the answer with its numbers."""
    from ..analysis.metrics import UNITS
    from ..studies import future_work as fw

    parts = [Text("The thesis's future-work claims, by Monte Carlo", style="bold")]
    for f in findings:
        columns = ("arm", *(f"{m} ({UNITS[m]})" for m in fw.METRICS))
        t = table(f"{f.study.question} ({f.scenario}): {f.runs} runs, seed {f.seed}; mean ± half-width of the 95% "
                  "interval of the mean",
                  columns, numeric=columns[1:])
        for arm in f.study.arms:
            cells = []
            for m in fw.METRICS:
                mean, lo, hi = fw.interval(f.per_run[arm.name][m])
                cells.append(f"{number(mean)}\n± {number((hi - lo) / 2, 2)}")
            t.add_row(arm.name, *cells)
        parts += [Text(""), t, Text(fw.answer_text(f), style="bold"),
                  Text("Reproduce an arm: " + f.command(f.study.challenger), style="dim")]
    return Group(*parts)


class _NoticeHandler(logging.Handler):
    """The compile notice (``_jit.compile_log``) in yellow on a console."""

    def __init__(self, console):
        super().__init__(logging.WARNING)
        self.console = console

    def emit(self, record):
        self.console.print(record.getMessage(), style="yellow", markup=False, highlight=False)


@contextlib.contextmanager
def compiling(console=None, timed=True):
    """Shows the line that says kernels are compiling (``_jit.compile_log``) in yellow on stderr while the
    body runs, and with ``timed``, how long the body took when it compiled."""
    from .._jit import compile_log, compile_notice

    console = console or Console(stderr=True)
    handler, propagate = _NoticeHandler(console), compile_log.propagate
    compile_log.addHandler(handler)
    compile_log.propagate = False
    start, compiled = time.perf_counter(), compile_notice.seconds
    try:
        yield
    finally:
        compile_log.removeHandler(handler)
        compile_log.propagate = propagate
    if timed and compile_notice.seconds > compiled:
        console.print(f"compiled and ran in {time.perf_counter() - start:.0f} s", style="yellow")


def run(out, runs, seed, workers=1, sections=None, force=False, mrclam=None):
    """``biotrack reproduce``: the report with a progress bar and a summary; returns the ``Report``."""
    from . import SECTIONS, ReportConfig, reproduce

    builders = SECTIONS if sections is None else sections
    config = ReportConfig(runs=runs, seed=seed, mrclam=mrclam)
    console = Console()
    start = time.perf_counter()
    with compiling(timed=False), RichProgress(runs, Console(stderr=True)) as progress:
        report = reproduce(out, config, builders, progress, workers=workers, force=force)
    seconds = time.perf_counter() - start
    console.print(summary_table(report, builders, seconds))
    ran = sum(o.ok for o in report.outcomes.values())
    console.print(f"{ran}/{len(report.outcomes)} simulations ran, {len(report.figure_files)} figures drawn; "
                  f"report in {report.out / 'report.html'} and {report.out / 'report.md'}")
    for problem in report.problems:
        console.print(f"[red]problem:[/red] {problem}")
    return report
