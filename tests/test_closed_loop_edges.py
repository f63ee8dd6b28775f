"""Non-finite runs the loader cannot prevent, found by the CLI property test and the edge search, pinned
here until the closed loop handles them (issue 16, items 1 and 2: a singular starting covariance, and a
non-finite or absurd command never executed). Each is a strict xfail: when the loop is fixed the test
passes, the mark fails the suite, and it is to be removed (with the property test's P0 filter)."""

import warnings

import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.control import SlidingMode


@pytest.mark.xfail(strict=True, reason="the run is repaired and finite now, but the stored covariance of step 0 is the singular P0 "
                                        "as given, so the NEES of --json cannot be computed (exit 1)")
@pytest.mark.parametrize("P0", ["0.0", "[1e-4, 0, 1e-4]"])
def test_a_singular_starting_covariance_keeps_the_run_finite(P0):
    out = CliRunner().invoke(main, ["run", "line-noise", "--set", "T=0.2", "--set", f"filter.P0={P0}", "--json"])
    assert out.exit_code in (0, 2), out.output  # repaired (0) or refused naming filter.P0 (2), never a NaN run
    assert out.exit_code == 0 or "filter.P0" in out.output


def test_a_singular_p0_run_is_reported_as_failed_and_saves_nothing(tmp_path):
    path = tmp_path / "never.npz"
    out = CliRunner().invoke(main, ["run", "line-noise", "--set", "T=0.2", "--set", "filter.P0=0.0", "--save", str(path)])
    if out.exit_code == 1:  # until the loop repairs P0: exit 1, what went wrong, nothing saved
        assert ("went non-finite at step" in out.output or "NEES/NIS could not be computed" in out.output), out.output
        assert "nothing saved" in out.output and not path.exists()


def test_the_svsf_survives_an_absurd_gain_of_a_controller_object():
    """An absurd command is never executed (the robot stops), so the SVSF never sees the motion that broke it."""
    sc = biotrack.load_scenario("line-noise", {"filter.type": "svsf", "noise.Q": 0.0, "noise.R": 1e-8, "T": 0.5,
                                               "controller.type": "sliding_mode"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = biotrack.simulate(sc, runs=2, seed=1, controller=SlidingMode(K_X=1e5, soft_start_tau=0.5))
    assert result.non_finite() is None
