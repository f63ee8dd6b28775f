"""The built-in plants as the compiled cycle runs them: one dispatch on the plant's kind code.

A plant's state is a float64 vector per run (``state_size`` of them) that its kernels update in place;
its first three entries are the pose the sensor reads, a physical plant's signals follow
(``plants.signals``). A new plant adds its kernels and one branch to each function here.
"""

from .._jit import jit_inline
from . import dynamic, kinematic, limited


@jit_inline
def start(kind, p, state, pose):
    """The plant's state at rest at the start pose (written into ``state``); returns the pose."""
    state[0], state[1], state[2] = pose
    if kind == limited.KIND:
        limited.start(p, state)
    elif kind == dynamic.KIND:
        dynamic.start(p, state)
    return pose


@jit_inline
def step(kind, p, state, k, v, w, dt):
    """Step k of the plant under the command (v, w) over dt (``state`` updated); returns the new pose."""
    if kind == limited.KIND:
        return limited.step(p, state, k, v, w, dt)
    if kind == dynamic.KIND:
        return dynamic.step(p, state, k, v, w, dt)
    return kinematic.kinematic_step(p, state, k, v, w, dt)
