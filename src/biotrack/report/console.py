"""The console side of ``biotrack reproduce``: a rich progress bar while it runs, a summary table at the end."""

import time

from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TaskProgressColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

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
                            TimeRemainingColumn(), TextColumn("{task.description}"), console=self.console)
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
    """Per section: its simulations (ran / failed), its verdict and the numbers behind it."""
    table = Table(title=f"biotrack reproduce: seed {report.config.seed}, {report.config.runs} Monte Carlo runs, {seconds:.1f} s")
    for col in ("section", "simulations", "verdict", "the numbers"):
        table.add_column(col, overflow="fold")
    for builder, section in zip(builders, report.sections):
        keys = {s.key for s in builder.simulations(report.config)}
        failed = sum(1 for k in keys if not report.outcomes[k].ok)
        sims = f"{len(keys) - failed}/{len(keys)} ran" + (f", [red]{failed} failed[/red]" if failed else "")
        if section.error:
            table.add_row(section.title, sims, "[red]not built[/red]", section.error)
        elif section.verdict:
            v = section.verdict
            table.add_row(section.title, sims, f"[{_STYLE[v.verdict]}]{v.verdict}[/]", v.because)
        else:
            table.add_row(section.title, sims, "–", "")
    return table


def run(out, runs, seed, workers=1, sections=None, force=False):
    """``biotrack reproduce``: the report with a progress bar and a summary; returns the ``Report``."""
    from . import SECTIONS, ReportConfig, reproduce

    builders = SECTIONS if sections is None else sections
    config = ReportConfig(runs=runs, seed=seed)
    console = Console()
    start = time.perf_counter()
    with RichProgress(runs, Console(stderr=True)) as progress:
        report = reproduce(out, config, builders, progress, workers=workers, force=force)
    seconds = time.perf_counter() - start
    console.print(summary_table(report, builders, seconds))
    ran = sum(o.ok for o in report.outcomes.values())
    console.print(f"{ran}/{len(report.outcomes)} simulations ran, {len(report.figure_files)} figures drawn; "
                  f"report in {report.out / 'report.html'} and {report.out / 'report.md'}")
    for problem in report.problems:
        console.print(f"[red]problem:[/red] {problem}")
    return report
