"""The controller protocol, and a checker that a controller of your own keeps it.

A controller is an object with

- ``state_size`` (int) and ``state_names`` (a name per state, or empty): the internal states each robot
  carries, as an array of shape (runs, state_size);
- ``initial_state(runs)`` -> that array at the start (the robot at rest);
- ``command(t, error, v_d, w_d, state, dt)`` -> ``(v, w, new_state)``: commands (runs,) from the
  body-frame errors (runs, 3) (2.55), the feed-forward v_d, w_d (runs,) at time t (s) and the control
  step dt (s). It returns new arrays and never writes into its inputs; row i of the output depends on
  row i of the input only (so run i gives the same numbers alone as in any batch).

Subclassing ``Controller`` gives the soft start (3.11) and input checks: write ``_command(error, v_d,
w_d, state, dt)`` with the feed-forward already scaled. ``check_controller`` tests the rules above on
random inputs.
"""

import numpy as np


def _fail(name, rule):
    raise ValueError(f"controller {name}: {rule}")


def check_controller(controller, runs=5, seed=0):
    """Raise ValueError unless ``controller`` keeps the protocol; returns it.

    Checked on random errors: shapes, finite commands, inputs left unchanged, the same answer twice,
    and each robot's commands the same alone as in the batch (to the bit).
    """
    name = type(controller).__name__
    for attr in ("initial_state", "command", "state_size"):
        if not hasattr(controller, attr):
            _fail(name, f"has no {attr} (see biotrack.control.protocol)")
    size = controller.state_size
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 0:
        _fail(name, f"state_size must be an integer >= 0, got {size!r}")
    names = tuple(getattr(controller, "state_names", ()))
    if names and len(names) != size:
        _fail(name, f"state_names must name each of the {size} states, got {names!r}")
    state = np.asarray(controller.initial_state(runs))
    if state.shape != (runs, size):
        _fail(name, f"initial_state({runs}) must have shape ({runs}, {size}), got {state.shape}")
    rng = np.random.default_rng(seed)
    error = np.column_stack([rng.normal(0, 1, runs), rng.normal(0, 1, runs), rng.uniform(-3, 3, runs)])
    v_d, w_d = rng.uniform(0.2, 1.5, runs), rng.normal(0, 1, runs)
    inputs = [a.copy() for a in (error, v_d, w_d, state)]
    out = controller.command(2.0, error, v_d, w_d, state, 0.01)
    if not (isinstance(out, tuple) and len(out) == 3):
        _fail(name, "command must return (v, w, new_state)")
    v, w, new_state = (np.asarray(a) for a in out)
    if v.shape != (runs,) or w.shape != (runs,):
        _fail(name, f"command must return v and w of shape ({runs},), got {v.shape} and {w.shape}")
    if np.asarray(new_state).shape != (runs, size):
        _fail(name, f"command must return a state of shape ({runs}, {size}), got {new_state.shape}")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        _fail(name, "commands must be finite for finite inputs")
    if not all(np.array_equal(a, b) for a, b in zip(inputs, (error, v_d, w_d, state))):
        _fail(name, "command must not write into its inputs")
    again = controller.command(2.0, error, v_d, w_d, state, 0.01)
    if not all(np.array_equal(a, b) for a, b in zip(out, again)):
        _fail(name, "command must give the same answer for the same inputs")
    for i in range(runs):
        one = controller.command(2.0, error[i : i + 1], v_d[i : i + 1], w_d[i : i + 1], state[i : i + 1], 0.01)
        if not (one[0][0] == v[i] and one[1][0] == w[i] and np.array_equal(one[2][0], new_state[i])):
            _fail(name, f"robot {i}'s commands differ alone and in the batch: rows must not depend on each other")
    return controller
