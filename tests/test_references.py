import math

import numpy as np
import pytest

from biotrack.references import Circle, Ellipse, FigureEight, FunctionReference, Line

t = np.linspace(0.0, 10.0, 101)
REFS = [Line((0.0, 4.0), 0.3, 1.2), Circle((1.0, -1.0), 1.5, 0.8, 0.2, "cw"), Ellipse((1.5, math.sqrt(1.5))), FigureEight()]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: r.type)
def test_analytic_derivatives_match_finite_differences(ref):
    h = 1e-5
    p, vel, acc = ref.derivatives(t)
    np.testing.assert_allclose(vel, (ref.derivatives(t + h)[0] - ref.derivatives(t - h)[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(acc, (ref.derivatives(t + h)[1] - ref.derivatives(t - h)[1]) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("ref", REFS, ids=lambda r: r.type)
def test_the_desired_heading_turns_at_w_d(ref):
    s = ref.sample(t)
    h = 1e-6
    dtheta = (ref.sample(t + h).pose[:, 2] - ref.sample(t - h).pose[:, 2]) / (2 * h)
    np.testing.assert_allclose(s.w_d, dtheta, atol=1e-5)
    np.testing.assert_allclose(s.v_d, np.linalg.norm(ref.derivatives(t)[1], axis=-1))


def test_closed_forms_of_the_thesis_paths():
    c = Circle(radius=1.5, rate=1.0).sample(t)
    np.testing.assert_allclose(c.v_d, 1.5)
    np.testing.assert_allclose(c.w_d, 1.0)
    assert np.allclose(c.pose[0], [1.5, 0.0, math.pi / 2])
    line = Line((0.0, 4.0), 0.0, 1.0).sample(t)
    np.testing.assert_allclose(line.pose[:, 1], 4.0)
    np.testing.assert_allclose(line.w_d, 0.0)
    e = Ellipse((1.5, math.sqrt(1.5))).sample(t)
    np.testing.assert_allclose(e.pose[:, 0] ** 2 + 1.5 * e.pose[:, 1] ** 2, 2.25)
    assert np.ptp(e.v_d) > 0.2 and np.ptp(e.w_d) > 0.2


def test_a_reference_from_user_functions_with_and_without_derivatives():
    circle = Circle(radius=2.0, rate=0.5)
    exact = FunctionReference(lambda s: circle.derivatives(s)[0], lambda s: circle.derivatives(s)[1], lambda s: circle.derivatives(s)[2])
    numeric = FunctionReference(lambda s: circle.derivatives(s)[0])
    np.testing.assert_array_equal(exact.sample(t).w_d, circle.sample(t).w_d)
    np.testing.assert_allclose(numeric.sample(t).w_d, 0.5, atol=1e-5)
    with pytest.raises(ValueError, match=r"reference\.position\(t\) must return shape"):
        FunctionReference(lambda s: s).sample(t)


def test_bad_references_are_refused():
    with pytest.raises(ValueError, match=r"reference\.radius must be a finite number > 0"):
        Circle(radius=0.0)
    with pytest.raises(ValueError, match=r"reference\.direction"):
        Circle(direction="up")
    with pytest.raises(ValueError, match=r"reference\.start must be a point"):
        Line(start=(1.0, 2.0, 3.0))
