import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", deadline=None, max_examples=60)
settings.load_profile("ci")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def require(module):
    """Import an optional part (an extra of pyproject) for a test: skipped where it is not installed,
    but under CI (the env var CI set, as .ci/run runs) a missing part FAILS the test instead."""
    import importlib
    import os

    if os.environ.get("CI"):
        return importlib.import_module(module)
    return pytest.importorskip(module)
