"""The reproduction report: every experiment of the thesis, its figures, and a verdict per claim.

``reproduce(out)`` runs the simulations that the report's sections need, builds the sections, draws
the figures and writes ``report.md``, ``report.html`` (self-contained), ``metrics.csv``, ``metrics.json``,
``sweep.csv`` and ``figures/*.png|svg`` into ``out``. ``biotrack reproduce`` is its command line.

The sections are ``SECTIONS``: the thesis's (``sections.SECTIONS``), the two future-work sections
(``future_work.FUTURE_WORK``), the physical robots' (``physics.PHYSICS``) and a real robot's numbers
(``real_robot.REAL_ROBOT``: a MRCLAM log replayed, given ``ReportConfig.mrclam``, and the thesis's loop on
the Create identified from it); pass another list to add or replace parts of the report.
"""

from dataclasses import dataclass, field
from pathlib import Path

from .document import Figure, Section, Table, Text, Verdict
from .experiments import Simulation, run_simulations
from .future_work import FUTURE_WORK
from .physics import PHYSICS
from .real_robot import REAL_ROBOT
from .sections import SECTIONS as THESIS_SECTIONS
from .sections import Content, ReportConfig, Results, SectionBuilder

SECTIONS = [*THESIS_SECTIONS, *FUTURE_WORK, *PHYSICS, *REAL_ROBOT]
"""The report's sections in order: the thesis's experiments and claims, its future-work claims, what the
speed jump costs a robot with limits (``physics``), then a real robot's numbers (``real_robot``)."""

__all__ = ["Content", "Figure", "Progress", "Report", "ReportConfig", "Section", "SectionBuilder", "SECTIONS",
           "Simulation", "Table", "Text", "Verdict", "reproduce"]


class Progress:
    """Hooks ``reproduce`` calls as it goes; the defaults do nothing (see ``console.RichProgress``)."""

    def simulations(self, simulations):
        """Called once with the list of simulations about to run."""

    def simulation_started(self, simulation):
        pass

    def simulation_done(self, outcome):
        pass

    def figures(self, names):
        """Called once with the names of the figures about to be drawn."""

    def figure_done(self, name, error=""):
        pass


@dataclass
class Report:
    """What ``reproduce`` made: the sections, every simulation's outcome, the figure files and any problems."""

    config: ReportConfig
    out: Path
    version: str
    sections: list = field(default_factory=list)
    outcomes: dict = field(default_factory=dict)
    figure_files: dict = field(default_factory=dict)
    figure_errors: dict = field(default_factory=dict)
    files: list = field(default_factory=list)

    @property
    def problems(self):
        return ([f"simulation {k} failed: {o.error}" for k, o in self.outcomes.items() if not o.ok]
                + [f"section {s.key!r} not built: {s.error}" for s in self.sections if s.error]
                + [f"figure {name} not drawn: {err}" for name, err in self.figure_errors.items()])

    @property
    def ok(self):
        """True when every simulation ran, every section was built and every figure drawn."""
        return not self.problems

    @property
    def verdicts(self):
        return [s.verdict for s in self.sections if s.verdict]


def _unique(simulations):
    seen = {}
    for sim in simulations:
        if sim.key in seen and seen[sim.key] != sim:
            raise ValueError(f"two sections define simulation {sim.key!r} differently")
        seen.setdefault(sim.key, sim)
    return list(seen.values())


def reproduce(out="biotrack-report", config=None, sections=None, progress=None, workers=1, draw_figures=True,
              force=False) -> Report:
    """Run the report's experiments and write the report into folder ``out``; returns the ``Report``.

    ``config`` is a ``ReportConfig`` (runs, seed, sweep); ``sections`` a list of ``SectionBuilder``
    (default ``SECTIONS``); ``progress`` a ``Progress``; ``workers`` the number of processes the
    simulations are spread over (the numbers do not depend on it); ``draw_figures=False`` writes the
    numbers and the text without figures (the metrics files are the same). A failed simulation or figure does not stop
    the others: it is recorded, and ``Report.ok`` is False; an interrupt (Ctrl-C) stops everything.

    ``out`` is checked before any work: it may be missing (its parent is created), empty or a previous
    biotrack report; a folder of other files is written into only with ``force``. The report is made in a
    folder beside ``out`` that takes its place when complete (``biotrack.runtime.outputs.staged_folder``), so
    ``out`` holds the previous complete report or this one, never a mix of both.
    """
    from .. import __version__
    from ..runtime import interrupts
    from ..runtime.outputs import check_folder, staged_folder
    from . import figures, render

    config = config or ReportConfig()
    sections = SECTIONS if sections is None else sections
    progress = progress or Progress()
    out = Path(out)
    out.resolve().parent.mkdir(parents=True, exist_ok=True)
    check_folder(out, "out", "report", force)
    report = Report(config=config, out=out, version=__version__)

    simulations = _unique(sim for builder in sections for sim in builder.simulations(config))
    progress.simulations(simulations)
    report.outcomes = run_simulations(simulations, config.runs, config.seed, progress.simulation_started,
                                      progress.simulation_done, workers=workers)
    results = Results(report.outcomes)
    report.sections = [builder.section(results, config) for builder in sections]

    blocks = [f for s in report.sections for f in s.figures] if draw_figures else []
    progress.figures([f.name for f in blocks])
    with staged_folder(out, "report", force) as stage:
        figure_dir = stage / "figures"
        figure_dir.mkdir()
        for block in blocks:
            interrupts.check()
            try:
                fig = block.draw()
                report.figure_files[block.name] = figures.save(fig, figure_dir, block.name)
                progress.figure_done(block.name)
            except Exception as exc:  # noqa: BLE001 - one broken figure must not lose the report
                interrupts.check()  # ... but an interrupt is not a broken figure
                report.figure_errors[block.name] = f"{type(exc).__name__}: {exc}"
                progress.figure_done(block.name, report.figure_errors[block.name])

        texts = {
            "metrics.csv": render.metrics_csv(report),
            "metrics.json": render.metrics_json(report),
            "sweep.csv": render.sweep_csv(report),
            "report.md": render.markdown(report),
            "report.html": render.to_html(report, figure_dir),
        }
        for name, text in texts.items():
            if text is not None:
                (stage / name).write_text(text, encoding="utf-8")
                report.files.append(out / name)
        interrupts.check()
    return report
