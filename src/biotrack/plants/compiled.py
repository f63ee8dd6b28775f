"""The built-in plants as the compiled cycle runs them: one dispatch on the plant's kind code.

A plant's state is a float64 vector per run (``state_size`` of them) that its kernels update in place,
column j of a (state_size, runs) array (so that a loop over runs reads the runs' poses side by side); its
first three entries are the pose the sensor reads, a physical plant's signals follow (``plants.signals``).
A new plant adds its kernels and one branch to each function here.
"""

from .._jit import jit_inline
from . import dynamic, kinematic, limited


@jit_inline
def start(kind, p, states, j, pose):
    """The plant's state at rest at the start pose (written into column j of ``states``); returns the pose."""
    states[0, j], states[1, j], states[2, j] = pose
    if kind == limited.KIND:
        limited.start(p, states[:, j])
    elif kind == dynamic.KIND:
        dynamic.start(p, states[:, j])
    return pose


@jit_inline
def step(kind, motion, p, states, j, k, v, w, dt):
    """Step k of the plant under the command (v, w) over dt (column j of ``states`` updated); returns the new
    pose. ``motion`` is the kinematic plant's branches (``kinematic.motion``), given by the caller."""
    if kind == limited.KIND:
        return limited.step(p, states[:, j], k, v, w, dt)
    if kind == dynamic.KIND:
        return dynamic.step(p, states[:, j], k, v, w, dt)
    pose = kinematic.kinematic_step(p, motion, (states[0, j], states[1, j], states[2, j]), k, v, w, dt)
    states[0, j], states[1, j], states[2, j] = pose
    return pose
