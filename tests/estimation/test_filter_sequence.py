"""filter_sequence: a filter over a logged sequence gives the estimates the closed loop had."""

import numpy as np
import pytest

import biotrack
from biotrack.estimation import FilteredSequence, filter_sequence


@pytest.mark.parametrize("filter_type", ["ekf", "ukf", "svsf", "particle"])
def test_the_estimates_of_a_simulated_run_from_its_measurements_and_commands(filter_type):
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0, "filter.type": filter_type, "faults.dropout_probability": 0.1})
    r = biotrack.simulate(sc, runs=[0, 4], seed=2)
    filt = sc.filter.build(sc.noise)
    u = np.stack([r.v, r.w], axis=-1)
    out = filter_sequence(filt, r.measurement, u, sc.dt, P0=sc.filter.initial_covariance(sc.noise), seed=2)
    assert isinstance(out, FilteredSequence) and out.steps == sc.steps
    if filter_type == "particle":  # its draws are keyed by run id: run 4 of the batch is run 1 here
        np.testing.assert_allclose(out.x[0], r.estimate[0], rtol=0, atol=1e-12)
        return
    np.testing.assert_allclose(out.x, r.estimate, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.P, r.covariance, rtol=0, atol=1e-15)
    assert np.array_equal(out.status, r.measurement_status)
    one = filter_sequence(filt, r.measurement[1], u[1], sc.dt, P0=sc.filter.initial_covariance(sc.noise))
    np.testing.assert_allclose(one.x, r.estimate[1], rtol=0, atol=1e-12)


def test_uneven_steps_and_bad_input():
    filt = biotrack.load_scenario("line-noise").filter.build(biotrack.load_scenario("line-noise").noise)
    z = np.zeros((4, 3))
    z[:, 0] = [0.0, 0.01, 0.03, 0.04]
    u = np.tile([1.0, 0.0], (3, 1))
    out = filter_sequence(filt, z, u, [0.01, 0.02, 0.01])
    assert out.x.shape == (4, 3) and np.all(np.isfinite(out.x))
    with pytest.raises(ValueError, match=r"u must hold one command per step"):
        filter_sequence(filt, z, u[:2], 0.01)
    with pytest.raises(ValueError, match=r"dt\[1\] must be a finite number of seconds > 0"):
        filter_sequence(filt, z, u, [0.01, 0.0, 0.01])
    with pytest.raises(ValueError, match=r"z must have shape"):
        filter_sequence(filt, np.zeros(3), u, 0.01)
