"""biotrack: trajectory-tracking control and state estimation for differential-drive robots.

The thesis's system: a bioinspired backstepping controller (a Grossberg shunting neuron in place of
backstepping's C1 e_X) with a Kalman filter in the loop. Start with ``simulate("line-4")``.

The names below are imported on first use (``import biotrack`` itself loads nothing heavy), so the
command line can begin, and take Ctrl-C as a command does, before numpy and numba are loaded.
"""

import importlib
import importlib.util
from typing import TYPE_CHECKING

__version__ = "0.1.0"

_WHERE = {
    "Metrics": ".analysis.metrics",
    "SimResult": ".analysis.results",
    "replay": ".data.replay",
    "StepStatus": ".estimation.health",
    "Tracker": ".online.tracker",
    "Scenario": ".scenario",
    "load_scenario": ".scenario",
    "shipped_scenarios": ".scenario",
    "simulate": ".sim.simulation",
    "simulate_metrics": ".sim.simulation",
}

_MOVED = {
    "bounds": ".scenario.bounds",
    "interrupts": ".runtime.interrupts",
    "presets": ".scenario.presets",
    "resources": ".runtime.resources",
}
"""Modules that moved into a subpackage, by the name the docs gave them (``biotrack.bounds``): still
resolved as attributes, with a DeprecationWarning naming the new one."""

__all__ = ["Metrics", "Scenario", "SimResult", "StepStatus", "load_scenario", "replay", "shipped_scenarios", "simulate", "simulate_metrics", "Tracker", "__version__"]


def __getattr__(name):
    """A name of ``__all__``, or a module of the package (``biotrack.control``), imported as it is first used."""
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    elif name in _MOVED:
        import warnings

        warnings.warn(f"biotrack.{name} moved to biotrack{_MOVED[name]}", DeprecationWarning, stacklevel=2)
        value = importlib.import_module(_MOVED[name], __name__)
    elif not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module 'biotrack' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted({*globals(), *_WHERE})


if TYPE_CHECKING:
    from .analysis.metrics import Metrics
    from .analysis.results import SimResult
    from .data.replay import replay
    from .estimation.health import StepStatus
    from .online.tracker import Tracker
    from .scenario import Scenario, load_scenario, shipped_scenarios
    from .sim.simulation import simulate, simulate_metrics
