import numpy as np
import pytest

import biotrack


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("line-noise", {}),
        ("circle-noise", {}),
        ("circle-1", {}),
        ("circle-noise", {"filter.type": "svsf"}),
        ("circle-noise", {"filter.type": "adaptive_ukf"}),
        ("circle-noise", {"filter.type": "particle", "filter.particles": 64}),  # seeded as run 0
    ],
)
def test_the_online_tracker_reproduces_the_simulated_commands(name, overrides):
    """Equal to rounding: the tracker predicts over t_k - t_(k-1), which differs from dt in the last bits."""
    sc = biotrack.load_scenario(name, {"T": 2.0, **overrides})
    r = biotrack.simulate(sc)
    tracker = biotrack.Tracker.from_scenario(sc)
    for k in range(sc.steps):
        v, w = tracker.step(r.time[k], r.measurement[0, k])
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(tracker.estimate, r.estimate[0, k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tracker.covariance, r.covariance[0, k], rtol=1e-7, atol=1e-15)


def test_the_tracker_refuses_bad_input():
    tracker = biotrack.Tracker.from_scenario("line-noise")
    tracker.step(0.0, [0.0, 2.5, 0.0])
    with pytest.raises(ValueError, match="t must increase"):
        tracker.step(0.0, [0.0, 2.5, 0.0])
    with pytest.raises(ValueError, match="z must be a pose"):
        tracker.step(0.1, [0.0, 2.5])
    with pytest.raises(ValueError, match="t must be finite"):
        tracker.step(float("nan"), [0.0, 2.5, 0.0])
