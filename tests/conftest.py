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


def _require(module):
    """The optional part ``module``: a skip when it is missing, a failure under CI (env var CI set)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"{module} is missing under CI ({exc}): the test extra must provide it", pytrace=False)
        pytest.skip(f"{module} is not installed ({exc})")


@pytest.fixture(scope="session")
def require():
    """``require(module)`` imports an optional part of the test extra, or skips (fails under CI)."""
    return _require
