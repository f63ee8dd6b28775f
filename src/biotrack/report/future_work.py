"""The report's sections on the thesis's two future-work claims (``biotrack.future_work``): the same
studies, simulated with the report's Monte Carlo runs and seed, as a table and an answer per scenario."""

from ..studies import future_work as fw
from .document import Table, Text, Verdict
from .experiments import Simulation
from .sections import Content, SectionBuilder


def _simulations(study):
    return {
        (scenario, arm.name): Simulation(f"future/{study.key}/{scenario}/{arm.name}", scenario, arm.overrides, monte_carlo=True, label=arm.name)
        for scenario in study.scenarios
        for arm in study.arms
    }


def _builder(number, study):
    def simulations(config):
        return list(_simulations(study).values())

    def build(results, config):
        findings = []
        for scenario in study.scenarios:
            per_run = {name: {m: results[sim.key].metrics().per_run[m] for m in fw.METRICS}
                       for (sc, name), sim in _simulations(study).items() if sc == scenario}
            findings.append(fw.Finding(study, scenario, config.runs, config.seed, per_run))
        blocks = [Text(study.context)]
        for f in findings:
            columns, rows = fw.table(f)
            blocks += [Table(columns, rows, caption=f"{f.scenario}: {config.runs} runs, seed {config.seed}; mean and 95% interval of the mean"),
                       Text(fw.answer_text(f))]
        answers = [f.answer for f in findings]
        verdict = Verdict(
            claim=study.question,
            verdict="confirmed" if all(a == "yes" for a in answers) else "not confirmed",
            because="; ".join(f"{f.scenario}: {f.answer}, paired difference {fw.format_interval(*f.difference(study.challenger, study.incumbent), digits=3)} m"
                              for f in findings),
            rule=f"{study.rule}; confirmed when the answer is yes on every scenario",
        )
        data = {f.scenario: {"answer": f.answer, "difference": list(f.difference(study.challenger, study.incumbent)),
                             "arms": {a: {m: fw.interval(v)[0] for m, v in ms.items()} for a, ms in f.per_run.items()}}
                for f in findings}
        return Content(tuple(blocks), verdict, data)

    return SectionBuilder(f"future-{number}", f"Future work {number}: {study.question}", simulations, build)


FUTURE_WORK = [_builder(i + 1, study) for i, study in enumerate(fw.STUDIES)]
"""One report section per study of ``biotrack.future_work``."""
