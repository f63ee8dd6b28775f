"""What a built-in component tells the compiled cycle: a kind code and a parameter vector.

Each built-in controller, filter and plant has a ``spec`` property: a ``Spec`` when the compiled
cycle (``biotrack.sim.cycle``) has its kernels, None otherwise (a component of the user's own, or a
subclass, whose methods may differ). The vector's layout belongs to the component's own module (named
slots there), so the compiled code reads no other module's attributes and dispatches on ``kind``
alone; a new gain touches its law's file and its config, nothing else.

The compiled dispatches take a kind as it comes (a check at every step would cost the loop its speed),
so a kind is checked once, where a compiled loop is entered (``check_kind``, called by
``sim.kinds.check_kinds``): a kind that no dispatch knows raises there, and never reaches one.
"""

import numbers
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


def check_kind(family, kind, kinds):
    """``kind`` as an int when it is one of ``kinds`` ({name: code}) of the ``family`` ("law", "filter",
    "plant", "sensor"); else a ValueError naming the family, the kind given and the kinds there are."""
    known = isinstance(kind, numbers.Integral) and not isinstance(kind, bool) and int(kind) in kinds.values()
    if not known:
        there = ", ".join(f"{code} ({name})" for name, code in sorted(kinds.items(), key=lambda item: item[1]))
        raise ValueError(f"the compiled cycle has no {family} of kind {kind!r}: its {family} kinds are {there}")
    return int(kind)
