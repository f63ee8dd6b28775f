"""What a built-in component tells the compiled cycle: a kind code and a parameter vector.

Each built-in controller, filter and plant has a ``spec`` property: a ``Spec`` when the compiled
cycle (``biotrack.sim.cycle``) has its kernels, None otherwise (a component of the user's own, or a
subclass, whose methods may differ). The vector's layout belongs to the component's own module (named
slots there), so the compiled code reads no other module's attributes and dispatches on ``kind``
alone; a new gain touches its law's file and its config, nothing else.
"""

from typing import NamedTuple

import numpy as np


class Spec(NamedTuple):
    """A component as the compiled cycle takes it: ``kind`` (a code of its family) and ``params`` (float64)."""

    kind: int
    params: np.ndarray


def spec(kind, *values):
    """A ``Spec`` from a kind code and the parameters in their slots' order (numbers or sequences)."""
    flat = [float(v) for value in values for v in np.ravel(value)]
    return Spec(int(kind), np.array(flat, dtype=np.float64))


def spec_of(component):
    """The component's ``Spec``, or None when it has none (the object path runs it)."""
    return getattr(component, "spec", None)
