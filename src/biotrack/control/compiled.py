"""The built-in laws as the compiled cycle runs them: one dispatch on the law's kind code.

Each law's module gives its ``KIND``, a ``compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt)``
reading its parameters from its own slots of p, and the ``spec`` of its controller object. A new law
adds one branch here and its entry in ``KINDS``.
"""

from .._jit import jit_inline
from . import backstepping, bioinspired, feedback_linearization, sliding_mode

KINDS = {"backstepping": backstepping.KIND, "bioinspired": bioinspired.KIND, "sliding_mode": sliding_mode.KIND,
         "feedback_linearization": feedback_linearization.KIND}
"""The law kinds ``law`` runs, by name: any other is refused where a compiled loop is entered (``sim.kinds.check_kinds``)."""


@jit_inline
def law(kind, p, e_X, e_Y, e_theta, v_d, w_d, state, dt):
    """The command (v, w) and the law's new state from the conditioned body-frame error and feed-forward."""
    if kind == bioinspired.KIND:
        return bioinspired.compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt)
    if kind == backstepping.KIND:
        return backstepping.compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt)
    if kind == sliding_mode.KIND:
        return sliding_mode.compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt)
    # the last of KINDS, feedback_linearization.KIND: no other kind gets here, for a kind not in KINDS is refused
    # once, where the compiled loop is entered (``sim.kinds.check_kinds``), not checked at every step
    return feedback_linearization.compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt)
