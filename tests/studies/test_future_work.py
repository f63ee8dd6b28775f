"""The future-work studies: paired arms on the same runs, answers from the stated rule, and the CLI."""

import numpy as np
import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.studies.future_work import STUDIES, future_work, interval, to_markdown

SHORT = {"T": 1.0}


@pytest.fixture(scope="module")
def findings():
    return future_work(runs=3, seed=4, overrides=SHORT)


def test_every_study_runs_on_each_of_its_scenarios(findings):
    assert [(f.study.key, f.scenario) for f in findings] == [
        ("adaptive_ukf", "high-noise"), ("svsf_mismatch", "line-noise"), ("svsf_mismatch", "circle-noise")
    ]
    for f in findings:
        assert set(f.per_run) == {a.name for a in f.study.arms}
        assert f.answer in ("yes", "no", "undecided")


def test_an_arm_is_the_simulation_its_command_names(findings):
    f = findings[2]
    arm = next(a for a in f.study.arms if a.name == "SVSF, mismatched")
    assert arm.overrides == {"filter.type": "svsf", "disturbance.wheel_radius_error": 0.1}
    r = biotrack.simulate(biotrack.load_scenario("circle-noise", {**SHORT, **arm.overrides}), runs=3, seed=4)
    assert np.array_equal(f.per_run[arm.name]["estimation_rmse"], r.metrics().per_run["estimation_rmse"])
    assert f.command(arm.name) == ("biotrack run circle-noise --runs 3 --seed 4 --set T=1.0 --set filter.type=svsf "
                                   "--set disturbance.wheel_radius_error=0.1")


def test_the_answer_follows_the_paired_interval(findings):
    f = findings[0]
    d = f.per_run[f.study.challenger]["estimation_rmse"] - f.per_run[f.study.incumbent]["estimation_rmse"]
    mean, lo, hi = f.difference(f.study.challenger, f.study.incumbent)
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    np.testing.assert_allclose([mean, lo, hi], [d.mean(), d.mean() - half, d.mean() + half])
    assert f.answer == ("yes" if hi < 0 else "no" if lo > 0 else "undecided")
    # the arms share their noise: the measurements (and so the raw measurement error) are the same
    none = f.per_run["no filter"]["estimation_rmse"]
    r = biotrack.simulate(biotrack.load_scenario("high-noise", SHORT), runs=3, seed=4)
    np.testing.assert_allclose(none, r.metrics().per_run["measurement_rmse"], rtol=1e-9)


def test_the_markdown_names_each_question_and_answer(findings):
    text = to_markdown(findings)
    for s in STUDIES:
        assert s.question in text
    assert text.count("**Answer (") == 3 and "mismatched / nominal" in text


def test_future_work_refuses_one_run():
    assert interval([1.0, 3.0])[0] == 2.0
    with pytest.raises(ValueError, match="runs must be an integer >= 2"):
        future_work(runs=1)


def test_the_cli_prints_and_writes_the_report(tmp_path):
    out = CliRunner().invoke(main, ["future-work", "--runs", "2", "--set", "T=0.3", "--out", str(tmp_path / "fw.md")])
    assert out.exit_code == 0, out.output
    assert "Under a 10% wheel-radius mismatch" in out.output
    assert (tmp_path / "fw.md").read_text().strip() == out.stdout.strip()  # not a terminal: the Markdown
    assert f"wrote {tmp_path / 'fw.md'}" in " ".join(out.stderr.split())
    bad = CliRunner().invoke(main, ["future-work", "--runs", "2", "--set", "T=-1"])
    assert bad.exit_code == 2 and "T must be a finite number > 0" in bad.output


def test_the_report_sections_answer_from_the_same_numbers():
    from biotrack.report import ReportConfig
    from biotrack.report.future_work import FUTURE_WORK
    from biotrack.report.sections import Results

    config = ReportConfig(runs=2, seed=4)
    builder = FUTURE_WORK[0]
    sims = builder.simulations(config)
    assert len(sims) == len(STUDIES[0].arms) and all(s.monte_carlo for s in sims)

    class Done:  # the outcome record the report hands its sections
        def __init__(self, result):
            self.result, self.ok = result, True

    shorter = {s.key: Done(biotrack.simulate(biotrack.load_scenario(s.scenario, {**SHORT, **s.overrides}), runs=2, seed=4)) for s in sims}
    section = builder.section(Results(shorter), config)
    assert not section.error and section.verdict.verdict in ("confirmed", "not confirmed")
    f = future_work(runs=2, seed=4, overrides=SHORT, studies=STUDIES[:1])[0]
    assert section.data["high-noise"]["answer"] == f.answer
    assert section.data["high-noise"]["difference"] == list(f.difference(f.study.challenger, f.study.incumbent))
