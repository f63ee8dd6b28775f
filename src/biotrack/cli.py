"""The command line: parse, build the scenario, simulate, print or save. Nothing else lives here.

Exit codes: 0 done; 1 the work failed (a simulation that went non-finite, an experiment or figure of
the report that failed, memory that ran out); 2 bad input (the message names the key or option and
the rule; output paths are checked before any work); 130 interrupted (Ctrl-C); 143 terminated (SIGTERM:
stopped as Ctrl-C stops it, nothing half-written left).

Every command that takes ``--seed`` defaults to ``scenario.DEFAULT_SEED`` (0) unless the scenario or
suite file names a seed of its own. What a person reads goes through ``report.console`` (tables that
keep every number at 80 columns); ``--json`` is for programs.
"""

import contextlib
import faulthandler
import functools
import os
import signal
import sys
import warnings
from pathlib import Path

import click

from .runtime import interrupts
from .runtime.resources import MAX_RUNS
from .scenario import DEFAULT_SEED, load_scenario, parse_value, shipped_scenarios

_as_process = {"yes": False}
"""Whether the command line runs as the process (``entry``), not called in one (a test's CliRunner)."""


class RunFailed(Exception):
    """The work itself failed (exit 1), e.g. a simulation whose histories went non-finite."""


def _clean_errors(fn):
    """Bad input ends the command with its message on one line and exit code 2, never a traceback;
    Ctrl-C ends it with exit code 130 (never swallowed: ``interrupts.watch``), SIGTERM to the process with 143."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with interrupts.watch(last=_as_process["yes"]), warnings.catch_warnings():
                warnings.showwarning = _show_warning
                return fn(*args, **kwargs)
        except interrupts.Terminated:
            click.echo("terminated", err=True)
            sys.exit(143)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)
        except ValueError as exc:
            click.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(2)
        except (RunFailed, interrupts.WorkersStalled) as exc:
            click.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(1)
        except MemoryError:
            click.echo("error: out of memory; lower --runs or T, or keep the metrics only (biotrack run --metrics-only)", err=True)
            sys.exit(1)
        except OSError as exc:  # an output that failed as it was written (a full disk): nothing of it is left
            click.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(1)

    return wrapper


def _one_line(exc):
    return " ".join(str(exc).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as one line on stderr, as the errors are: ``warning: ...``."""
    click.echo(f"warning: {_one_line(message)}", err=True)


def _overrides(pairs):
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set takes key=value, got {pair!r}")
        try:
            out[key.strip()] = parse_value(value.strip())
        except ValueError as exc:
            raise ValueError(f"--set {key.strip()}: {exc}") from None
    return out


_FORCE = click.option("--force", is_flag=True, help="Replace existing output that is not a previous biotrack output.")


def _console(stderr=False):
    from rich.console import Console

    return Console(stderr=stderr)


def _simulate(sc, runs, seed):
    from .report.console import compiling
    from .sim.simulation import simulate

    with compiling():
        return simulate(sc, runs=runs, seed=seed)


def _source_of(source, settings):
    """A saved result (``.npz``) as it is, or a scenario (shipped name or TOML file) to simulate; and its name."""
    from .analysis.results import SimResult

    if source.endswith(".npz") and Path(source).is_file():
        if settings:
            raise ValueError("--set changes a scenario; a saved result is shown as it was run")
        result = SimResult.load(source)
        return result, result.name
    sc = load_scenario(source, _overrides(settings))
    return sc, sc.name


def _check_run_index(source, runs, run_index):
    """Refuse a --run that the result (saved, or of --runs runs) will not have, before any work."""
    from .analysis.results import SimResult

    count = source.runs if isinstance(source, SimResult) else runs
    if run_index >= count:
        raise ValueError(f"--run must be below the {count} run(s) of {'the saved result' if isinstance(source, SimResult) else '--runs'}, got {run_index}")


def _result_of(source, runs, seed):
    """``source`` of ``_source_of`` as a result: a scenario simulated."""
    from .analysis.results import SimResult

    return source if isinstance(source, SimResult) else _simulate(source, runs, seed)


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
    if sys.__stderr__ is not None:  # a crash in native code (a kernel, a library) prints every thread's Python stack
        with contextlib.suppress(OSError, ValueError):
            faulthandler.enable(file=sys.__stderr__, all_threads=True)


def entry():
    """The command line as the process (``__main__.main``: the ``biotrack`` command, ``python -m biotrack``):
    ``main``, the command's last act being to ignore Ctrl-C (``interrupts.watch(last=True)``; here for those
    ``_clean_errors`` does not wrap)."""
    _as_process["yes"] = True
    try:
        code = main.main(standalone_mode=False)
    except click.exceptions.Abort:  # Ctrl-C before the command's own handler (click's parsing): the same end
        click.echo("interrupted", err=True)
        code = 130
    except click.ClickException as exc:
        exc.show()
        code = exc.exit_code
    except SystemExit as exc:  # the command's own end: an interrupted one ends the process at once
        if exc.code in (130, 143):
            _end_now(exc.code)
        raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if code == 130:
        _end_now(code)
    sys.exit(code if isinstance(code, int) else 0)


def _end_now(code):
    """End an interrupted command's process at once: its work was stopped and what it was writing dropped
    (every output is staged in a ``with`` block, already left). The interpreter's own exit would still
    tear down every module (numba's, LLVM's: most of a second of CPU) and join the threads of a process
    pool that was ended, unbounded. multiprocessing's own clean-up is kept (its finalizers of priority >= 0,
    which its exit hook runs first: each bounded), or its resource tracker reports the pool's semaphores as
    leaked on stderr."""
    import multiprocessing.util

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(Exception):
        multiprocessing.util._run_finalizers(0)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


@main.command("list")
def list_scenarios():
    """List the shipped scenarios (the thesis's experiments)."""
    names = shipped_scenarios()
    width = max(map(len, names))
    for name in names:
        click.echo(f"{name:{width}s} {load_scenario(name).description}")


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
@click.option("--runs", default=1, show_default=True, type=click.IntRange(min=1, max=MAX_RUNS), help="Monte Carlo runs.")
@SEED
@SET
@click.option("--json", "as_json", is_flag=True,
              help="Print the metrics, the scenario as run and the consistency as one JSON object (strict: null, flagged, where a metric has no value).")
@click.option("--save", type=click.Path(dir_okay=False), help="Save the full result (.npz).")
@click.option("--metrics-only", is_flag=True,
              help="Keep the metrics only (streaming: memory grows with the runs alone); no NEES/NIS, no --save.")
@click.option("--plot", "plot_to", type=click.Path(dir_okay=False), help="Draw a run's figure (.png, .svg, .pdf).")
@click.option("--animate", "animate_to", type=click.Path(dir_okay=False), help="Animate a run (.gif, .mp4).")
@RUN
@FPS
@_FORCE
@_clean_errors
def run(scenario, runs, seed, settings, as_json, save, metrics_only, plot_to, animate_to, run_index, fps, force):
    """Simulate SCENARIO (a shipped name or a TOML file) and print its metrics."""
    import numpy as np

    from .analysis.metrics import MAY_BE_UNDEFINED
    from .report.console import compiling, metrics_table
    from .runtime import resources, strict_json
    from .runtime.outputs import check_file
    from .sim.simulation import simulate_metrics

    if metrics_only and (save or plot_to or animate_to):
        raise ValueError("--save, --plot and --animate need the histories, which --metrics-only does not keep: choose")
    if run_index >= runs:
        raise ValueError(f"--run must be below --runs ({runs}), got {run_index}")
    _check_figure_outputs(plot_to, animate_to, "--plot", "--animate")
    for path, option in ((save, "--save"), (plot_to, "--plot"), (animate_to, "--animate")):
        if path:
            check_file(path, option, force)
    sc = load_scenario(scenario, _overrides(settings))
    replayable = not metrics_only and sc.filter.type != "none" and sc.build_filter().replayable
    resources.check_memory(sc, runs, histories=not metrics_only, consistency=replayable, runs_name="--runs")
    if metrics_only:
        with compiling():
            result, metrics = None, simulate_metrics(sc, runs=runs, seed=seed, progress=True if sys.stderr.isatty() else None)
        for name, values in metrics.per_run.items():
            if name not in MAY_BE_UNDEFINED and not all(map(_finite, values)):
                raise RunFailed(f"scenario {sc.name!r}: the simulation went non-finite ({name} has no value); "
                                "run it without --metrics-only to see where")
    else:
        try:
            result = _simulate(sc, runs, seed)
        except np.linalg.LinAlgError as exc:  # a filter's matrix gone singular: the run failed, not the input
            raise RunFailed(f"scenario {sc.name!r}: the simulation failed: {exc}") from None
        where = result.non_finite()
        if where:
            raise RunFailed(f"scenario {sc.name!r}: the simulation went non-finite: {where}" + ("; nothing saved" if save else ""))
        metrics = result.metrics()
    consistency, consistency_reason = None, None
    if replayable:
        try:
            consistency = result.consistency()  # NEES / NIS against chi-square
        except np.linalg.LinAlgError as exc:  # the run stands; only the figure has no value
            consistency_reason = f"NEES/NIS could not be computed: {exc}"
    wrote = [] if result is None else _write_outputs(result, save, plot_to, animate_to, run_index, fps)  # last: only for a whole run
    used_seed = sc.seed if seed is None else seed
    if as_json:
        doc = {"scenario": sc.name, "runs": runs, "seed": used_seed, "scenario_as_run": sc.to_dict(), "metrics": metrics.to_dict(),
               "consistency": None if consistency is None else consistency.to_dict(), "files": [str(p) for p in wrote]}
        if consistency_reason:
            doc["consistency_reason"] = consistency_reason
        click.echo(strict_json.dumps(doc))
        return
    console = _console()
    title = f"{sc.name}: {sc.controller.type} controller, filter {sc.filter.type}, {runs} run(s), seed {used_seed}"
    console.print(metrics_table(title, metrics))
    if consistency is not None:
        console.print(consistency.summary(), markup=False)  # its brackets are bounds, not styles
    elif consistency_reason:
        console.print(consistency_reason)
    for path in wrote:
        console.print(f"wrote {path}")


def _finite(x):
    return x == x and abs(x) != float("inf")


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


def _check_figure_outputs(figure, animation, figure_option="--out", animation_option="--out"):
    """Refuse a figure or an animation of a kind not written (or an .mp4 without ffmpeg) before any work."""
    if figure or animation:
        from .report.run_figures import check_animation_path, check_figure_path

        if figure:
            check_figure_path(figure, figure_option)
        if animation:
            check_animation_path(animation, animation_option)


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
@click.option("--out", type=click.Path(dir_okay=False), help="Figure file (.png, .svg, .pdf; default NAME.png).")
@_FORCE
@_clean_errors
def plot(source, settings, runs, seed, run_index, out, force):
    """Draw one run: (a) position, (b) angular and (c) linear velocity against the reference, with the
    measurements and the estimate where there are."""
    from .runtime.outputs import check_file

    source, name = _source_of(source, settings)
    _check_run_index(source, runs, run_index)
    out = out or f"{name}.png"
    _check_figure_outputs(out, None)
    check_file(out, "--out", force)
    path = _save_plot(_result_of(source, runs, seed), out, run_index)
    click.echo(f"wrote {path}")


@main.command()
@click.argument("source", metavar="SCENARIO|RESULT.npz")
@SET
@click.option("--runs", default=1, show_default=True, type=click.IntRange(min=1), help="Runs to simulate (a scenario).")
@SEED
@RUN
@FPS
@click.option("--out", type=click.Path(dir_okay=False),
              help="Animation file: .gif (Pillow) or .mp4 (ffmpeg, pip install 'biotrack[anim]'); default NAME.gif.")
@_FORCE
@_clean_errors
def animate(source, settings, runs, seed, run_index, fps, out, force):
    """Animate one run: the robot with its wheels, the reference ahead, the trail, the measurements, the
    estimate with its 95% ellipse, and v and ω as they are commanded."""
    from .runtime.outputs import check_file

    source, name = _source_of(source, settings)
    _check_run_index(source, runs, run_index)
    out = out or f"{name}.gif"
    _check_figure_outputs(None, out)
    check_file(out, "--out", force)
    path = _save_animation(_result_of(source, runs, seed), out, run_index, fps)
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
@_FORCE
@_clean_errors
def compare(suite, runs, seed, out, jobs, settings, no_figures, paths, conditions, controllers, filters, force):
    """Run SUITE (a shipped name or a TOML file): controllers x filters x scenarios x seeds, ranked."""
    from .report.console import compiling
    from .runtime.outputs import check_folder
    from .studies.compare import run_suite

    check_folder(out, "--out", "comparison", force)
    with compiling(timed=False):
        result = run_suite(suite, runs=runs, seed=seed, overrides=_overrides(settings), jobs=jobs, progress=True,
                           paths=paths or None, conditions=conditions or None, filters=filters or None,
                           only_controllers=controllers or None)
    written = result.save(out, figures=not no_figures, force=force)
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
@click.option("--out", default="biotrack-report", show_default=True, type=click.Path(file_okay=False),
              help="Folder for the report, figures and metrics (replaced whole when complete).")
@click.option("--runs", default=200, show_default=True, type=click.IntRange(min=2), help="Monte Carlo runs per noise setting.")
@click.option("--seed", default=DEFAULT_SEED, show_default=True, type=click.IntRange(min=0), help="Seed of every experiment.")
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Processes to spread the simulations over (worth it for large --runs). The numbers do not depend on it.")
@click.option("--mrclam", envvar="BIOTRACK_MRCLAM", type=click.Path(exists=True, file_okay=False),
              help="A MRCLAM dataset's folder to replay in the section on a real robot's numbers (biotrack data fetch mrclam 6 "
                   "--to data; or env BIOTRACK_MRCLAM). Without it the section says how to get it.")
@_FORCE
@_clean_errors
def reproduce(out, runs, seed, jobs, mrclam, force):
    """Rerun every experiment of the thesis and write the report (Markdown, HTML, figures, metrics)."""
    from .report.console import run as run_report
    from .runtime.outputs import check_folder

    check_folder(out, "--out", "report", force)
    report = run_report(out, runs, seed, workers=jobs, force=force, mrclam=mrclam)
    sys.exit(0 if report.ok else 1)


@main.command("future-work")
@click.option("--runs", default=200, show_default=True, type=click.IntRange(min=2), help="Monte Carlo runs per arm.")
@click.option("--seed", default=DEFAULT_SEED, show_default=True, type=click.IntRange(min=0), help="Seed (every arm shares the runs' noise).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field in every arm, e.g. T=5.")
@click.option("--out", type=click.Path(dir_okay=False), help="Also write the Markdown to this file.")
@click.option("--markdown", is_flag=True, help="Print Markdown (the default when the output is not a terminal).")
@_FORCE
@_clean_errors
def future_work(runs, seed, settings, out, markdown, force):
    """Answer the thesis's two future-work claims (§5) by Monte Carlo: the adaptive UKF at Q = R = 1e-4,
    the SVSF under a 10% wheel-radius mismatch; prints tables and the answers."""
    from .report.console import compiling, future_work_tables
    from .runtime.outputs import check_file, write_text
    from .studies.future_work import future_work as answer
    from .studies.future_work import to_markdown

    if out:
        check_file(out, "--out", force)
    with compiling(timed=False):
        findings = answer(runs=runs, seed=seed, overrides=_overrides(settings))
    text = to_markdown(findings)
    if out:
        write_text(out, text + "\n")
    console = _console()
    if markdown or not console.is_terminal:
        click.echo(text)
    else:
        console.print(future_work_tables(findings))
    if out:
        _console(stderr=True).print(f"wrote {out}")


@main.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option("--robot", "robots", default="all", show_default=True, help="A robot's number, several as 1,3, or all.")
@click.option("--filter", "filters", multiple=True, help="A filter type to replay (repeatable, or all; default the settings').")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a setting (filter.*, sensor.*, replay.*).")
@click.option("--settings", "settings_from", type=click.Path(exists=True, dir_okay=False),
              help="Settings from a TOML file (filter, sensor, replay sections: what --save-settings writes), under --set.")
@click.option("--tune", "tune_on", type=click.Path(exists=True, file_okay=False),
              help="Choose the settings on this other dataset first (the UKF's or EKF's), then replay DATASET with them.")
@click.option("--tune-robots", default="all", show_default=True, help="The robots of the --tune dataset to choose on.")
@click.option("--samples", default=400, show_default=True, type=click.IntRange(min=4, max=100_000), help="Candidates --tune tries.")
@click.option("--tune-motion", default="identify", show_default=True, type=click.Choice(("identify", "search")),  # data.tune.MOTION (a test holds them equal)
              help="--tune's command scale and lag: fitted by identify on the --tune robots and held, or searched with the rest.")
@click.option("--save-settings", type=click.Path(dir_okay=False), help="Write the settings --tune chose (TOML).")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON (per robot and their mean) instead of a table.")
@click.option("--plot", "plot_to", type=click.Path(dir_okay=False), help="Draw the first robot's replay (.png, .svg, .pdf).")
@click.option("--animate", "animate_to", type=click.Path(dir_okay=False), help="Animate the first robot's replay (.gif, .mp4).")
@FPS
@click.option("--speed", default=20.0, show_default=True, type=click.FloatRange(min=0.1, max=1000.0),
              help="Times the log's time the animation plays at.")
@click.option("--force", is_flag=True, help="Overwrite the --plot, --animate and --save-settings files.")
@_clean_errors
def replay(dataset, robots, filters, settings, settings_from, tune_on, tune_robots, samples, tune_motion, save_settings, as_json, plot_to,
           animate_to, fps, speed, force):
    """Replay a robot's log (a MRCLAM dataset folder) through the filter and score it against the ground truth.

    With --tune OTHER, the settings are first chosen on OTHER (never on DATASET itself: the same folder is
    refused unless --tune-robots and --robot name robots apart), then DATASET is replayed with them."""
    from .data import mrclam
    from .data import replay as replays
    from .report.console import compiling, number, table
    from .runtime import strict_json
    from .runtime.outputs import check_file

    _check_figure_outputs(plot_to, animate_to, "--plot", "--animate")
    for path, option in ((plot_to, "--plot"), (animate_to, "--animate"), (save_settings, "--save-settings")):
        if path:
            check_file(path, option, force)
    base = {}
    if settings_from:
        base, left = replays.settings_file(settings_from)
        if left:
            click.echo(f"warning: {settings_from}: a replay reads the filter, sensor and replay sections; left: {', '.join(left)}", err=True)
    base.update(_overrides(settings))
    if save_settings and not tune_on:
        raise ValueError("--save-settings writes what --tune chose: give --tune")
    kinds = list(replays.FILTERS) if "all" in filters else list(filters)
    for kind in kinds:
        if kind not in replays.FILTERS:
            raise ValueError(f"--filter must be one of {', '.join(replays.FILTERS)} or all, got {kind!r}")
    groups = [{**base, "filter.type": k} for k in kinds] or [base]
    data = mrclam.load(dataset)
    numbers = None if robots == "all" else _robot_numbers(robots)
    tuned = None
    if tune_on:
        tuned = _tune(data, numbers, tune_on, tune_robots, samples, tune_motion, kinds, base)
        groups = [dict(tuned.overrides)]
        if save_settings:
            from .runtime.outputs import write_text

            write_text(save_settings, tuned.to_toml())
    with compiling():
        result = replays.replay(data, numbers, groups)
    rows = [result.metrics(i) for i in range(len(groups))]
    if as_json:
        out = [{"filter": result.settings[i].filter_type, **rows[i]} for i in range(len(groups))]
        doc = {"dataset": str(data.path), **out[0]} if len(out) == 1 else {"dataset": str(data.path), "filters": out}
        click.echo(strict_json.dumps(doc))
    else:
        cols = ("filter", "robot", "pos m", "head rad", "max m", "NEES", "in 95%", "used", "gated")
        t = table(f"{data.path.name}: the estimate against the ground truth", cols, numeric=cols[2:], whole=cols)
        for i, m in enumerate(rows):
            for row in m["robots"] + [dict(m["mean"], robot="mean")]:
                t.add_row(result.settings[i].filter_type, str(row["robot"]), number(row["position_rmse"], 3), number(row["heading_rmse"], 3),
                          number(row["max_position_error"], 3), number(row["nees"], 3), number(row["inside_95"], 2),
                          number(round(row["readings_used"])), number(round(row["readings_rejected"])))
        _console().print(t)
        for i, m in enumerate(rows):
            _console().print(f"{result.settings[i].filter_type}: {number(m['mean']['us_per_step'], 3)} us a logged command")
    if plot_to:
        from .report.run_figures import save_figure

        save_figure(result.plot(), plot_to)
        if not as_json:
            _console().print(f"wrote {plot_to}")
    if animate_to:
        result.animate(animate_to, fps=fps, speed=speed)
        if not as_json:
            _console().print(f"wrote {animate_to}")


def _tune(data, numbers, tune_on, tune_robots, samples, motion, kinds, base):
    """The settings chosen on the --tune dataset, refused where it is the data to be replayed."""
    from .data import mrclam
    from .data.tune import tune

    train = mrclam.load(tune_on)
    train_numbers = None if tune_robots == "all" else _robot_numbers(tune_robots)
    if Path(tune_on).resolve() == Path(data.path).resolve():
        chosen = set(train_numbers or [r.number for r in train.robots])
        judged = set(numbers or [r.number for r in data.robots])
        if chosen & judged:
            raise ValueError(f"--tune: the settings would be chosen on the robots they are judged on ({', '.join(map(str, sorted(chosen & judged)))}); "
                             "give another dataset, or --tune-robots and --robot apart")
    if len(kinds) > 1 or (kinds and kinds[0] not in ("ukf", "ekf")):
        raise ValueError("--tune chooses the settings of one filter, the UKF's or the EKF's: give --filter ukf or --filter ekf")
    click.echo(f"choosing settings on {train.path.name} ({samples} candidates)", err=True)
    result = tune(train, train_numbers, samples, filter_type=kinds[0] if kinds else base.get("filter.type", "ukf"), base=base, motion=motion)
    click.echo(f"chosen on {result.chosen_on}: position RMSE {result.metrics['position_rmse']:.4f} m, NEES "
               f"{result.metrics['nees']:.3f}, inside 95% {result.metrics['inside_95']:.3f}", err=True)
    return result


def _robot_numbers(text):
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"--robot must be a robot's number, several as 1,3, or all, got {text!r}") from None


@main.group()
def ros():
    """ROS 2 nodes: the tracker, a simulated robot, a log's replay (needs the extra: pip install 'biotrack[ros]').

    ROS arguments follow --ros-args; every scenario key is also a parameter:

    \b
    biotrack ros sim circle-1 &
    biotrack ros track circle-1 --ros-args -p controller.C2:=3.0 -p odom_timeout:=1.0
    biotrack ros replay MRCLAM_Dataset6 --robot 1 &
    biotrack ros track line-noise --ros-args -p localizer:=true -p use_sim_time:=true
    """


_ROS_COMMAND = {"ignore_unknown_options": True, "allow_extra_args": True}


def _ros_node(run):
    """Run a node; without the ROS 2 wheels exit 2 with the extra to install."""
    from .ros import MissingROS

    try:
        sys.exit(run())
    except MissingROS as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)


@ros.command("track", context_settings=_ROS_COMMAND)
@click.argument("scenario")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field by its dotted key.")
@click.argument("ros_args", nargs=-1, type=click.UNPROCESSED)
@_clean_errors
def ros_track(scenario, settings, ros_args):
    """Node biotrack_tracker: odom (nav_msgs/Odometry) in, cmd_vel out, SCENARIO's reference, controller and filter."""
    from .ros import run_tracker

    _ros_node(lambda: run_tracker(scenario, _overrides(settings), ros_args))


@ros.command("sim", context_settings=_ROS_COMMAND)
@click.argument("scenario")
@click.option("--lockstep", is_flag=True, help="Step only when the command answering the last odometry has arrived.")
@click.option("--seed", default=None, type=click.IntRange(min=0), help="Seed of the noise (default: the scenario's).")
@click.option("--clock", is_flag=True, help="Publish /clock (sim time from 0) and stamp on it, for nodes with use_sim_time:=true.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help="Override a field by its dotted key.")
@click.argument("ros_args", nargs=-1, type=click.UNPROCESSED)
@_clean_errors
def ros_sim(scenario, lockstep, seed, clock, settings, ros_args):
    """Node biotrack_sim: SCENARIO's robot with its noise, for its horizon T; publishes odom and /tf, obeys cmd_vel."""
    from .ros import run_sim

    _ros_node(lambda: run_sim(scenario, _overrides(settings), lockstep, seed, ros_args, clock))

@ros.command("replay", context_settings=_ROS_COMMAND)
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option("--robot", default=1, show_default=True, type=click.IntRange(1, 5), help="The robot of the log to play.")
@click.option("--start", default=0.0, show_default=True, type=float, help="Seconds after the log's first stamp to play from.")
@click.option("--duration", default=None, type=float, help="Seconds of log to play (default: to its end).")
@click.option("--rate", default=1.0, show_default=True, type=float, help="Times real time.")
@click.argument("ros_args", nargs=-1, type=click.UNPROCESSED)
@_clean_errors
def ros_replay(dataset, robot, start, duration, rate, ros_args):
    """Node biotrack_replay: a UTIAS MRCLAM log (DATASET: its MRCLAM_DatasetN folder) as odom, amcl_pose and /clock."""
    from .ros import run_replay

    _ros_node(lambda: run_replay(dataset, robot, start, duration, rate, ros_args))


class _SweepGroup(click.Group):
    """``biotrack sweep FILE ...`` runs a sweep; ``biotrack sweep report DIR`` reports on one."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


def _sweep_errors(fn):
    """Bad input and a missing extra end with exit 2, a sweep that could not finish with exit 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .studies.sweep import MissingExtra, SweepError

        try:
            return fn(*args, **kwargs)
        except (ValueError, MissingExtra) as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except SweepError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(1)
        except OSError as exc:  # a disk that fills or fails after the checks
            click.echo(f"error: cannot write {exc.filename or 'the output'}: {exc.strerror or exc}; the parts written stay, "
                       "and --resume finishes the sweep", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("interrupted: the parts written stay, and --resume finishes the sweep", err=True)
            sys.exit(130)

    return wrapper


@main.group(cls=_SweepGroup)
def sweep():
    """Sweep scenario keys on a Dask cluster: biotrack sweep SWEEP.toml, then biotrack sweep report DIR."""


@sweep.command("run")
@click.argument("sweep_file", metavar="SWEEP.toml")
@click.option("--scheduler", metavar="tcp://HOST:PORT", help="Run on this Dask cluster (default: a local one).")
@click.option("--workers", type=click.IntRange(min=1), help="Worker processes of the local cluster (default: one per core).")
@click.option("--out", type=click.Path(file_okay=False), help="Output folder (default: biotrack-sweep-NAME).")
@click.option("--resume", is_flag=True, help="Write only the parts not there yet.")
@_sweep_errors
def sweep_run(sweep_file, scheduler, workers, out, resume):
    """Run SWEEP.toml (a shipped name or a file): every point x runs, into Parquet parts."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn

    from .runtime.progress import remaining_column
    from .studies.sweep import check_out, load_sweep, require_extra, run_sweep, sweep_name

    require_extra("distributed", "pyarrow")
    out = check_out(out or f"biotrack-sweep-{sweep_name(sweep_file)}", resume)  # before any work
    console = Console()
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), TaskProgressColumn(), remaining_column())
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("validating points", total=None)
        s = load_sweep(sweep_file, progress=lambda done, total: bar.update(task, completed=done, total=total))
        bar.update(task, description="parts", completed=0, total=None)
        outcome = run_sweep(s, out, scheduler=scheduler, workers=workers, resume=resume, log=console.print,
                            progress=lambda done, total: bar.update(task, completed=done, total=total))
    console.print(str(outcome))
    console.print(f"report: biotrack sweep report {outcome.out}")


@sweep.command("report")
@click.argument("folder", metavar="DIR", type=click.Path(file_okay=False, exists=True))
@_sweep_errors
def sweep_report(folder):
    """Best settings per metric, the Pareto front and sensitivity figures of a sweep, into DIR/report/."""
    from rich.console import Console

    from .studies.sweep import console_tables, require_extra, write_report

    require_extra("pyarrow")
    summary, written = write_report(folder)
    console = Console()
    for table in console_tables(summary):
        console.print(table)
    if not summary.complete:
        console.print(f"incomplete: {summary.parts_present} of {summary.parts_expected} parts")
    console.print(f"wrote {len(written)} files to {folder}/report/")


# ---- real robots' logs: biotrack data ... ------------------------------------------------------


@main.group()
def data():
    """Real robots' logs: fetch a published dataset (the UTIAS MRCLAM logs)."""


@data.command("fetch")
@click.argument("name", type=click.Choice(["mrclam"]))
@click.argument("number", type=click.IntRange(1, 9))
@click.option("--to", "to", required=True, type=click.Path(file_okay=False), help="Folder to put MRCLAM_DatasetN in (it must exist).")
@click.option("--url", default=None, metavar="URL",
              help="Download from this address instead (a mirror: a template with {n}, or a folder ending in /; file:// works). "
                   "Default: $BIOTRACK_MRCLAM_URL, else the dataset's page.")
@click.option("--force", is_flag=True, help="Fetch again and replace a MRCLAM_DatasetN already there.")
@_clean_errors
def data_fetch(name, number, to, url, force):
    """Download dataset NUMBER (1-9) of NAME, check it and unpack it as TO/MRCLAM_DatasetN (a folder that
    loads already is kept, unless --force)."""
    from .data.fetch import FetchError, dataset_url, fetch_mrclam

    address = dataset_url(number, url)
    there = (Path(to) / f"MRCLAM_Dataset{number}").exists() and not force
    try:
        folder = fetch_mrclam(number, to, url=url, progress=True if sys.stderr.isatty() else None, force=force)
    except FetchError as exc:
        raise RunFailed(str(exc)) from None
    from .data import mrclam

    dataset = mrclam.load(folder)
    span = max(log.duration for log in dataset.robots)
    origin = "already there, kept (--force fetches it again)" if there else f"from {address}"
    click.echo(f"{folder}: {len(dataset.robots)} robots, {len(dataset.landmarks)} landmarks, {span:.0f} s ({origin})")


@main.command("identify")
@click.argument("dataset", type=click.Path(file_okay=False, exists=True))
@click.option("--out", type=click.Path(dir_okay=False), help="Write the identified robot as a scenario (TOML) that biotrack run takes.")
@click.option("--robot", "robots", default="all", show_default=True, metavar="N|all", help="Fit on robot N (1-5) or on all of them.")
@click.option("--path", "path_name", type=click.Choice(["circle", "line"]), default="circle", show_default=True,
              help="The thesis's path the written scenario drives, slowed to the robot's speed.")
@click.option("--bootstrap", default=200, show_default=True, type=click.IntRange(min=0), help="Block-bootstrap draws of the intervals (0: none).")
@click.option("--seed", default=DEFAULT_SEED, show_default=True, type=click.IntRange(min=0), help="Seed of the bootstrap.")
@click.option("--json", "as_json", is_flag=True, help="Print the fitted values and intervals as JSON.")
@_FORCE
@_clean_errors
def identify_command(dataset, out, robots, path_name, bootstrap, seed, as_json, force):
    """Fit, from DATASET (a MRCLAM folder), how the robot answers its commands and what its camera's errors
    are, with intervals; print them and write them as a scenario (--out)."""
    from .data import mrclam
    from .data.identify import identify
    from .runtime import strict_json
    from .runtime.outputs import check_file, write_text

    if out:
        check_file(out, "--out", force)
    if robots == "all":
        numbers = None
    else:
        try:
            numbers = [int(robots)]
        except ValueError:
            raise ValueError(f"--robot must be a robot's number (1-5) or all, got {robots!r}") from None
    data = mrclam.load(dataset)
    found = identify(data, robots=numbers, bootstrap=bootstrap, seed=seed, progress=True if sys.stderr.isatty() else None)
    text = None
    if out:
        doc = found.scenario(path_name, name=Path(out).stem)
        text = found.to_toml(doc)
        write_text(out, text)
    if as_json:
        click.echo(strict_json.dumps({**found.to_dict(), "scenario": None if out is None else str(out)}))
        return
    console = _console()
    console.print(found.table())
    if out:
        console.print(f"wrote {out}: biotrack run {out}", soft_wrap=True)  # a path is never broken
