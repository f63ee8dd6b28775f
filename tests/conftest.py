import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", deadline=None, max_examples=60)
settings.load_profile("ci")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def require(module, extra):
    """Import an extra's module, or skip the tests that need it; under CI (``CI`` set), where every
    extra is installed, a missing one fails instead."""
    import importlib
    import os

    try:
        return importlib.import_module(module)
    except ImportError:
        message = f"{module} is not installed (pip install 'biotrack[{extra}]')"
        if os.environ.get("CI"):
            pytest.fail(f"under CI every extra must be installed: {message}", pytrace=False)
        pytest.skip(message, allow_module_level=True)
