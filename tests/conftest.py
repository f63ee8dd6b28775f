import importlib
import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", deadline=None, max_examples=60)
settings.load_profile("ci")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def require(module, extra=None):
    """Import an optional part of the test extra, or skip the tests that need it; under CI (``CI`` set),
    where every extra is installed, a missing one fails instead. Called at a module's top level, it
    skips the whole module."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        message = f"{module} is not installed ({exc})" + (f": pip install 'biotrack[{extra}]'" if extra else "")
        if os.environ.get("CI"):
            pytest.fail(f"under CI every extra must be installed: {message}", pytrace=False)
        pytest.skip(message, allow_module_level=True)


@pytest.fixture(name="require", scope="session")
def require_fixture():
    """``require(module)`` as a fixture, for the tests that take it as an argument."""
    return require


def user_pose_model():
    """The thesis's model given as a user would: own Python functions, so the general kernels run."""
    from biotrack.estimation import StateSpaceModel
    from biotrack.estimation.models import pose_measurement_jacobian
    from biotrack.geometry import POSE_ANGLES
    from biotrack.robot import unicycle_jacobian, unicycle_model

    def f(x, u, dt, params):
        return unicycle_model(x, u, dt, params)

    def h(x, params):
        return x.copy()

    return StateSpaceModel(f=f, h=h, F=unicycle_jacobian, H=pose_measurement_jacobian, n=3, m=3, nu=2,
                           state_angles=POSE_ANGLES, meas_angles=POSE_ANGLES)
