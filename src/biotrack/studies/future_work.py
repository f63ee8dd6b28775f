"""The thesis's two future-work claims (§5), answered by Monte Carlo on the same seeded runs.

Each ``Study`` asks one question (its ``context`` says how it is put to the simulator). Every arm of a
study simulates the same runs (same seed, so the same noise): the comparison is paired, per run, and
each answer comes from the 95% interval of the paired difference in ``estimation_rmse`` (position error
of the estimate against the true pose, m) by the rule the study states.
"""

from dataclasses import dataclass

from ..analysis.metrics import mean_interval
from ..scenario import DEFAULT_SEED, load_scenario
from ..sim.simulation import simulate

METRICS = ("estimation_rmse", "estimation_heading_rmse", "tracking_rmse", "command_roughness")


@dataclass(frozen=True)
class Arm:
    """One filter set-up of a study: a name and the scenario overrides that make it."""

    name: str
    overrides: dict


@dataclass(frozen=True)
class Study:
    """A question, the scenarios it is asked on, its arms, and the pair whose difference answers it."""

    key: str
    question: str
    context: str
    scenarios: tuple
    arms: tuple
    challenger: str
    incumbent: str
    rule: str


THESIS_TUNING = {"filter.Q": 1e-6}
MISMATCH = {"disturbance.wheel_radius_error": 0.1}

STUDIES = (
    Study(
        key="adaptive_ukf",
        question="At Q = R = 1e-4 (Fig. 5.1) does the adaptive UKF beat the fixed one?",
        context=(
            "At Q = R = 1e-4 (Fig. 5.1, scenario high-noise) the thesis's UKF \"fails\" and the robot \"tends to follow "
            "its own model\"; an adaptive term is proposed. The fixed UKF is run as the thesis tuned it for its other "
            "experiments (Q = 1e-6: the filter trusts its model) and, as an oracle, with the true Q = 1e-4; the adaptive "
            "UKF (Sage-Husa, forgetting factor 0.99) starts from the thesis's tuning and estimates Q (R known), or Q and R."
        ),
        scenarios=("high-noise",),
        arms=(
            Arm("UKF, thesis tuning (Q = 1e-6)", THESIS_TUNING),
            Arm("adaptive UKF (Q) from Q = 1e-6", {**THESIS_TUNING, "filter.type": "adaptive_ukf"}),
            Arm("adaptive UKF (Q and R) from Q = 1e-6", {**THESIS_TUNING, "filter.type": "adaptive_ukf", "filter.adapt": "QR"}),
            Arm("UKF, true Q = 1e-4 (oracle)", {}),
            Arm("no filter", {"filter.type": "none"}),
        ),
        challenger="adaptive UKF (Q) from Q = 1e-6",
        incumbent="UKF, thesis tuning (Q = 1e-6)",
        rule="yes when the 95% interval of the paired difference (adaptive - fixed) lies below 0, no when above, else undecided",
    ),
    Study(
        key="svsf_mismatch",
        question="Under a 10% wheel-radius mismatch is the SVSF more robust than the UKF?",
        context=(
            "The thesis expects the SVSF to stay accurate \"regardless of the system model's change\". Here the plant's "
            "wheels are 10% larger than the model's (disturbance.wheel_radius_error = 0.1: the robot drives and turns 10% "
            "faster than commanded), on the thesis's noisy line and circle (Q = 1e-6, R = 1e-4), against the same runs "
            "without the mismatch. SVSF: boundary layer 3 standard deviations of R per axis, gamma = 0.1; SVSF-KF: the "
            "variable layer with that limit."
        ),
        scenarios=("line-noise", "circle-noise"),
        arms=tuple(
            Arm(f"{name}{', mismatched' if mis else ''}", {**over, **(MISMATCH if mis else {})})
            for mis in (False, True)
            for name, over in (
                ("UKF", {}),
                ("SVSF", {"filter.type": "svsf"}),
                ("SVSF-KF", {"filter.type": "svsf", "filter.layer": "variable"}),
                ("no filter", {"filter.type": "none"}),
            )
        ),
        challenger="SVSF, mismatched",
        incumbent="UKF, mismatched",
        rule="per scenario: yes when the 95% interval of the paired difference (SVSF - UKF, both mismatched) lies below 0, no when above, else undecided",
    ),
)


interval = mean_interval
"""Mean and 95% interval of the mean of per-run values, as ``biotrack run`` prints them."""


@dataclass(frozen=True)
class Finding:
    """One study on one scenario: per-arm metrics (per run) and the answer from the paired difference."""

    study: Study
    scenario: str
    runs: int
    seed: int
    per_run: dict  # arm name -> {metric: (runs,) array}
    overrides: dict = None  # applied to every arm

    def difference(self, a, b, metric="estimation_rmse"):
        """Mean and 95% interval of the per-run difference a - b."""
        return interval(self.per_run[a][metric] - self.per_run[b][metric])

    @property
    def answer(self):
        _, lo, hi = self.difference(self.study.challenger, self.study.incumbent)
        return "yes" if hi < 0 else "no" if lo > 0 else "undecided"

    def command(self, arm):
        """The CLI command that reproduces one arm's numbers."""
        arm_overrides = next(a for a in self.study.arms if a.name == arm).overrides
        sets = " ".join(f"--set {k}={v}" for k, v in {**(self.overrides or {}), **arm_overrides}.items())
        return f"biotrack run {self.scenario} --runs {self.runs} --seed {self.seed}" + (f" {sets}" if sets else "")


def run_study(study, scenario, runs=200, seed=DEFAULT_SEED, overrides=None):
    """One study on one scenario; ``overrides`` (e.g. a shorter ``T``) apply to every arm."""
    per_run = {}
    for arm in study.arms:
        result = simulate(load_scenario(scenario, {**(overrides or {}), **arm.overrides}), runs=runs, seed=seed)
        per_run[arm.name] = {m: result.metrics().per_run[m] for m in METRICS}
    return Finding(study, scenario, runs, seed, per_run, dict(overrides or {}))


def future_work(runs=200, seed=DEFAULT_SEED, overrides=None, studies=STUDIES):
    """Every study on each of its scenarios: a list of ``Finding``."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 2:
        raise ValueError(f"runs must be an integer >= 2 (an interval needs two runs), got {runs!r}")
    return [run_study(s, sc, runs, seed, overrides) for s in studies for sc in s.scenarios]


def format_interval(mean, lo, hi, digits=4):
    """'mean [lo, hi]' to ``digits`` significant digits."""
    return f"{mean:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def table(finding):
    """Columns and rows (arm, then each metric's mean and 95% interval) of one finding."""
    rows = tuple((a.name, *(format_interval(*interval(finding.per_run[a.name][m])) for m in METRICS)) for a in finding.study.arms)
    return ("filter", *METRICS), rows


def answer_text(finding):
    """The answer, the paired numbers behind it (every metric), the mismatch growth where there is one, the rule."""
    s, f = finding.study, finding
    diff = f.difference(s.challenger, s.incumbent)
    ratio = interval(f.per_run[s.challenger]["estimation_rmse"] / f.per_run[s.incumbent]["estimation_rmse"])
    others = "; ".join(f"{m} {format_interval(*f.difference(s.challenger, s.incumbent, m), digits=3)}" for m in METRICS[1:])
    text = (f"Answer ({f.scenario}): {f.answer}. estimation_rmse of {s.challenger} minus {s.incumbent}, paired per run: "
            f"{format_interval(*diff, digits=3)} m, ratio {format_interval(*ratio, digits=3)}; the other metrics' paired differences: {others}.")
    names = [a.name for a in s.arms]
    growth = [
        f"{n} {format_interval(*interval(f.per_run[n + ', mismatched']['estimation_rmse'] / f.per_run[n]['estimation_rmse']), digits=3)}"
        for n in names if n + ", mismatched" in names
    ]
    if growth:
        text += " estimation_rmse mismatched / nominal, paired per run: " + "; ".join(growth) + "."
    return text + f" Rule: {s.rule}."


def to_markdown(findings):
    """The findings as Markdown: per study and scenario a table of the arms and the answer with its numbers."""
    lines = ["# The thesis's future-work claims, by Monte Carlo", ""]
    for f in findings:
        columns, rows = table(f)
        lines += [f"## {f.study.question} ({f.scenario})", "", f"{f.runs} runs, seed {f.seed}; mean and 95% interval of the mean.", ""]
        lines += ["| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        lines += ["", f"**{answer_text(f)}**", "", "Reproduce an arm: `" + f.command(f.study.challenger) + "`", ""]
    return "\n".join(lines)
