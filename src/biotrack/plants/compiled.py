"""The built-in plants as the compiled cycle runs them: one dispatch on the plant's kind code.

A plant's state is a float64 vector per run (``state_size`` of them) that its kernels update in place,
column j of a (state_size, runs) array (so that a loop over runs reads the runs' poses side by side); its
first three entries are the pose the sensor reads, a physical plant's signals follow (``plants.signals``).
A new plant adds its kernels and one branch to each function here. The dispatch is inlined into its
caller (``jit_piece``), so that a caller with the kind as a constant compiles that plant alone.
"""

from .._jit import jit_piece
from . import dynamic, kinematic, limited

LIMITED, DYNAMIC = limited.KIND, dynamic.KIND
"""The kinds as constants of this module (numba takes another module's attribute as a value, not a constant)."""
KINDS = {"kinematic": kinematic.KIND, "limited": LIMITED, "dynamic": DYNAMIC}
"""The plant kinds ``start`` and ``step`` run, by name: any other is refused where a compiled loop or the
compiled world is entered (``sim.kinds.check_kinds``), so it never reaches them."""


@jit_piece
def start(kind, p, states, j, pose):
    """The plant's state at rest at the start pose (written into column j of ``states``); returns the pose."""
    states[0, j], states[1, j], states[2, j] = pose
    if kind == LIMITED:
        limited.start(p, states[:, j])
    elif kind == DYNAMIC:
        dynamic.start(p, states[:, j])
    # else kinematic.KIND, the last of KINDS (no other gets here: ``sim.kinds.check_kinds``), whose state is the pose alone
    return pose


@jit_piece
def step(kind, motion, p, states, j, k, v, w, dt):
    """Step k of the plant under the command (v, w) over dt (column j of ``states`` updated); returns the new
    pose. ``motion`` is the kinematic plant's branches (``kinematic.motion``), given by the caller."""
    if kind == LIMITED:
        return limited.step(p, states[:, j], k, v, w, dt)
    if kind == DYNAMIC:
        return dynamic.step(p, states[:, j], k, v, w, dt)
    # the last of KINDS, kinematic.KIND: no other kind gets here (refused on the way in: ``sim.kinds.check_kinds``)
    pose = kinematic.kinematic_step(p, motion, (states[0, j], states[1, j], states[2, j]), k, v, w, dt)
    states[0, j], states[1, j], states[2, j] = pose
    return pose
