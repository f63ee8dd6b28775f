"""The command line: parse, build the scenario, simulate, print or save. Nothing else lives here.

Every command that takes ``--seed`` defaults to ``scenario.DEFAULT_SEED`` (0) unless the scenario or
suite file names a seed of its own. What a person reads goes through ``report.console`` (tables that
keep every number at 80 columns); ``--json`` is for programs.
"""

import functools
import json
import math
import sys
from pathlib import Path

import click

from .scenario import DEFAULT_SEED, load_scenario, parse_value, shipped_scenarios


def _clean_errors(fn):
    """Bad input ends the command with its message and exit code 2, never a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except ValueError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)

    return wrapper


def _overrides(pairs):
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set takes key=value, got {pair!r}")
        out[key.strip()] = parse_value(value.strip())
    return out


def _console(stderr=False):
    from rich.console import Console

    return Console(stderr=stderr)


def _strict(value):
    """A JSON document with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def _simulate(sc, runs, seed):
    from .report.console import compiling
    from .sim.simulation import simulate

    with compiling():
        return simulate(sc, runs=runs, seed=seed)


def _result_of(source, settings, runs, seed):
    """A saved result (``.npz``) as it is, or a scenario (shipped name or TOML file) simulated."""
    from .analysis.results import SimResult

    if source.endswith(".npz") and Path(source).is_file():
        if settings:
            raise ValueError("--set changes a scenario; a saved result is shown as it was run")
        return SimResult.load(source)
    return _simulate(load_scenario(source, _overrides(settings)), runs, seed)


SET = click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field by its dotted key.")
SEED = click.option("--seed", default=None, type=click.IntRange(min=0),
                    help=f"Seed (default: the scenario's, {DEFAULT_SEED} unless its file says).")
RUN = click.option("--run", "run_index", default=0, show_default=True, type=click.IntRange(min=0),
                   help="Which run to plot or animate.")
FPS = click.option("--fps", default=25, show_default=True, type=click.IntRange(1, 120), help="Frames per second of the animation.")


@click.group()
@click.version_option(package_name="biotrack")
def main():
    """biotrack: tracking control and state estimation for differential-drive robots."""


@main.command("list")
def list_scenarios():
    """List the shipped scenarios (the thesis's experiments)."""
    for name in shipped_scenarios():
        click.echo(f"{name:14s} {load_scenario(name).description}")


@main.command()
@click.argument("scenario")
@SET
@_clean_errors
def show(scenario, settings):
    """Print SCENARIO (a shipped name or a TOML file), with any --set applied, as a TOML file of its own:
    save it, change it, run it with `biotrack run FILE.toml`."""
    sc = load_scenario(scenario, _overrides(settings))
    click.echo(sc.to_toml(), nl=False)


@main.command()
@click.argument("scenario")
@click.option("--runs", default=1, show_default=True, type=click.IntRange(min=1), help="Monte Carlo runs.")
@SEED
@SET
@click.option("--json", "as_json", is_flag=True, help="Print the metrics, the scenario as run and the consistency as one JSON object.")
@click.option("--save", type=click.Path(dir_okay=False, writable=True), help="Save the full result (.npz).")
@click.option("--plot", "plot_to", type=click.Path(dir_okay=False, writable=True), help="Draw a run's figure (.png, .svg, .pdf).")
@click.option("--animate", "animate_to", type=click.Path(dir_okay=False, writable=True), help="Animate a run (.gif, .mp4).")
@RUN
@FPS
@_clean_errors
def run(scenario, runs, seed, settings, as_json, save, plot_to, animate_to, run_index, fps):
    """Simulate SCENARIO (a shipped name or a TOML file) and print its metrics."""
    from .report.console import metrics_table

    sc = load_scenario(scenario, _overrides(settings))
    if run_index >= runs:
        raise ValueError(f"--run must be below --runs ({runs}), got {run_index}")
    result = _simulate(sc, runs, seed)
    metrics = result.metrics()
    replayable = sc.filter.type != "none" and sc.filter.build(sc.noise).replayable
    consistency = result.consistency() if replayable else None  # NEES / NIS against chi-square
    wrote = _write_outputs(result, save, plot_to, animate_to, run_index, fps)
    if as_json:
        doc = {"scenario": sc.name, "runs": runs, "seed": result.seed, "scenario_as_run": sc.to_dict(),
               "metrics": metrics.to_dict(), "consistency": None if consistency is None else consistency.to_dict(),
               "files": [str(p) for p in wrote]}
        click.echo(json.dumps(_strict(doc), allow_nan=False))
        return
    console = _console()
    title = f"{sc.name}: {sc.controller.type} controller, filter {sc.filter.type}, {result.runs} run(s), seed {result.seed}"
    console.print(metrics_table(title, metrics))
    if consistency is not None:
        console.print(consistency.summary())
    for path in wrote:
        console.print(f"wrote {path}")


def _write_outputs(result, save, plot_to, animate_to, run_index, fps):
    """The files a command was asked for; returns their paths."""
    wrote = []
    if save:
        result.save(save)
        wrote.append(Path(save))
    if plot_to:
        wrote.append(_save_plot(result, plot_to, run_index))
    if animate_to:
        wrote.append(_save_animation(result, animate_to, run_index, fps))
    return wrote


def _save_plot(result, out, run_index):
    from .report.run_figures import plot_run, save_figure

    return save_figure(plot_run(result, run_index), out)


def _save_animation(result, out, run_index, fps):
    from .report.run_figures import animate_run

    with _console(stderr=True).status(f"drawing {out}"):
        return animate_run(result, out, run=run_index, fps=fps)


@main.command()
@click.argument("source", metavar="SCENARIO|RESULT.npz")
@SET
@click.option("--runs", default=1, show_default=True, type=click.IntRange(min=1), help="Runs to simulate (a scenario).")
@SEED
@RUN
@click.option("--out", type=click.Path(dir_okay=False, writable=True), help="Figure file (.png, .svg, .pdf; default NAME.png).")
@_clean_errors
def plot(source, settings, runs, seed, run_index, out):
    """Draw one run: (a) position, (b) angular and (c) linear velocity against the reference, with the
    measurements and the estimate where there are."""
    result = _result_of(source, settings, runs, seed)
    path = _save_plot(result, out or f"{result.name}.png", run_index)
    click.echo(f"wrote {path}")


@main.command()
@click.argument("source", metavar="SCENARIO|RESULT.npz")
@SET
@click.option("--runs", default=1, show_default=True, type=click.IntRange(min=1), help="Runs to simulate (a scenario).")
@SEED
@RUN
@FPS
@click.option("--out", type=click.Path(dir_okay=False, writable=True),
              help="Animation file: .gif (Pillow) or .mp4 (ffmpeg, pip install 'biotrack[anim]'); default NAME.gif.")
@_clean_errors
def animate(source, settings, runs, seed, run_index, fps, out):
    """Animate one run: the robot with its wheels, the reference ahead, the trail, the measurements, the
    estimate with its 95% ellipse, and v and ω as they are commanded."""
    result = _result_of(source, settings, runs, seed)
    path = _save_animation(result, out or f"{result.name}.gif", run_index, fps)
    click.echo(f"wrote {path}")


@main.command()
@click.argument("suite", default="standard")
@click.option("--runs", default=None, type=click.IntRange(min=1), help="Monte Carlo runs per cell (default: the suite's).")
@click.option("--seed", default=None, type=click.IntRange(min=0), help=f"Seed (default: the suite's, {DEFAULT_SEED} unless its file says).")
@click.option("--out", default="biotrack-compare", show_default=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--jobs", default=None, type=click.IntRange(min=1), help="Processes (default: one per core).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field of every scenario.")
@click.option("--no-figures", is_flag=True, help="Write the tables only.")
@click.option("--path", "paths", multiple=True, help="Only this path of the suite (repeatable).")
@click.option("--condition", "conditions", multiple=True, help="Only this condition (repeatable).")
@click.option("--controller", "controllers", multiple=True, help="Only this controller (repeatable).")
@click.option("--filter", "filters", multiple=True, help="Only this filter type (repeatable).")
@_clean_errors
def compare(suite, runs, seed, out, jobs, settings, no_figures, paths, conditions, controllers, filters):
    """Run SUITE (a shipped name or a TOML file): controllers x filters x scenarios x seeds, ranked."""
    from .report.console import compiling
    from .studies.compare import run_suite

    with compiling(timed=False):
        result = run_suite(suite, runs=runs, seed=seed, overrides=_overrides(settings), jobs=jobs, progress=True,
                           paths=paths or None, conditions=conditions or None, filters=filters or None,
                           only_controllers=controllers or None)
    written = result.save(out, figures=not no_figures)
    console = _console()
    console.print(_ranks_table(result))
    for path in written:
        console.print(f"wrote {path}")


def _ranks_table(result):
    from .report.console import table

    ranks = result.mean_ranks()
    t = table(f"{result.suite.name}: mean rank by {result.suite.rank_by} over the paths ({result.runs} runs, seed {result.seed})",
              ("controller", "filter", *ranks.columns), numeric=tuple(ranks.columns))
    for (controller, filt), row in ranks.iterrows():
        t.add_row(controller, filt, *(f"{v:.1f}" if v == v else "" for v in row))
    return t


@main.command()
@click.option("--out", default="biotrack-report", show_default=True, type=click.Path(file_okay=False, writable=True),
              help="Folder for the report, figures and metrics.")
@click.option("--runs", default=200, show_default=True, type=click.IntRange(min=2), help="Monte Carlo runs per noise setting.")
@click.option("--seed", default=DEFAULT_SEED, show_default=True, type=click.IntRange(min=0), help="Seed of every experiment.")
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Processes to spread the simulations over (worth it for large --runs). The numbers do not depend on it.")
@_clean_errors
def reproduce(out, runs, seed, jobs):
    """Rerun every experiment of the thesis and write the report (Markdown, HTML, figures, metrics)."""
    from .report.console import run as run_report

    report = run_report(out, runs, seed, workers=jobs)
    sys.exit(0 if report.ok else 1)


@main.command("future-work")
@click.option("--runs", default=200, show_default=True, type=click.IntRange(min=2), help="Monte Carlo runs per arm.")
@click.option("--seed", default=DEFAULT_SEED, show_default=True, type=click.IntRange(min=0), help="Seed (every arm shares the runs' noise).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field in every arm, e.g. T=5.")
@click.option("--out", type=click.Path(dir_okay=False, writable=True), help="Also write the Markdown to this file.")
@click.option("--markdown", is_flag=True, help="Print Markdown (the default when the output is not a terminal).")
@_clean_errors
def future_work(runs, seed, settings, out, markdown):
    """Answer the thesis's two future-work claims (§5) by Monte Carlo: the adaptive UKF at Q = R = 1e-4,
    the SVSF under a 10% wheel-radius mismatch; prints tables and the answers."""
    from .report.console import compiling, future_work_tables
    from .studies.future_work import future_work as answer
    from .studies.future_work import to_markdown

    with compiling(timed=False):
        findings = answer(runs=runs, seed=seed, overrides=_overrides(settings))
    text = to_markdown(findings)
    if out:
        Path(out).write_text(text + "\n")
    console = _console()
    if markdown or not console.is_terminal:
        click.echo(text)
    else:
        console.print(future_work_tables(findings))
    if out:
        _console(stderr=True).print(f"wrote {out}")
