"""The memory a simulation needs, estimated before anything is allocated, against the memory available.

``check_memory(scenario, runs)`` raises ``ResourceError`` (a ``ValueError``) naming T, dt and the runs,
and suggesting the streaming mode (``simulate_metrics``, ``biotrack run --metrics-only``), when the
estimate does not fit; ``simulate`` and ``simulate_metrics`` call it first, so a run too large for the
machine is refused at once instead of ending in a ``MemoryError`` (or the machine swapping).

The estimate per robot-step (one run, one time) is the bytes of a ``SimResult`` (``history_bytes``,
read from its arrays' shapes and dtypes: about 185 bytes) plus the larger of the working memory of the
loop and that of what follows it (metrics, NEES/NIS), measured with ``tracemalloc`` for each way of
running (the constants below; ``tests/test_resources.py`` holds the estimate above the measured peak
and within 1.5 times of it).
"""

import math
import os
from pathlib import Path

MAX_RUNS = 10**8
"""The most runs a simulation may have (``--runs``): 16 GB of metrics alone in the streaming mode."""

WORK_COMPILED = 24
"""Working bytes per robot-step of the compiled loop beyond the result (the wheel speeds' stack)."""
WORK_PYTHON_LOOP = 48
"""... of the object path, the loop over steps (a step's arrays at a time, the filter's temporaries)."""
WORK_METRICS = 40
"""... of ``SimResult.metrics()`` afterwards (the per-step errors of one metric at a time)."""
WORK_CONSISTENCY = 144
"""... of ``SimResult.consistency()`` afterwards (the NEES over every step at once), plus:"""
CONSISTENCY_FIXED = 6_000_000
"""the replay of the filter's priors, a bounded number of robot-steps at a time."""
STREAMING_PER_RUN = 224
"""Bytes per run of the compiled loop's streaming metrics (measured: 195)."""
PARTICLE_BYTES = 96
"""Bytes per particle and run of the particle filter (particles, weights, draws, the moved copy)."""
USABLE = 0.9
"""The share of the available memory a simulation may plan to take."""


class ResourceError(ValueError):
    """A simulation would not fit in the memory available (or asks for more runs than ``MAX_RUNS``)."""


def available_memory():
    """Bytes this process can still allocate without swapping, or None when the system does not say.

    The smallest of: /proc/meminfo's MemAvailable, the cgroup's limit less its usage (containers), and
    (where /proc is missing) os.sysconf's available physical pages.
    """
    found = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (("memory.max", "memory.current"), ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes")):
        try:
            cap = Path("/sys/fs/cgroup", limit).read_text().strip()
            if cap != "max" and int(cap) < 1 << 60:
                found.append(max(0, int(cap) - int(Path("/sys/fs/cgroup", usage).read_text())))
        except (OSError, ValueError):
            pass
    if not found:
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (AttributeError, ValueError, OSError):
            return None
    return min(found)


def history_bytes(scenario, controller=None):
    """Bytes of a ``SimResult`` per run and time step (the arrays of shape (runs, steps + 1, ...))."""
    controller = scenario.controller.build() if controller is None else controller
    per_step = 8 * (3 + 3 + 3 + 9)  # true pose, measurement, estimate, covariance
    per_step += 8 * (1 + 1 + 2)  # v, w, wheel speeds (one per step, counted per time)
    per_step += 8 * ("v_s" in getattr(controller, "state_names", ()))
    per_step += 1 + scenario.faults.active  # status flags, injected faults
    return per_step


def _compiled(scenario, controller, filt, plant):
    from ..sim import cycle

    return cycle.compiled_path(controller, filt, scenario.plant if plant is None else plant)


def _state_size(plant):
    try:
        return max(0, int(getattr(plant, "state_size", 0)))
    except (TypeError, ValueError):
        return 0


def estimate(scenario, runs, *, histories=True, consistency=False, controller=None, filter=None, plant=None, chunk=1000):
    """Bytes a simulation of ``runs`` runs needs at its peak: with histories (``simulate``, then
    ``metrics()`` and, when asked, ``consistency()``) or streaming (``simulate_metrics``, which runs
    components outside the compiled loop through ``simulate``, ``chunk`` runs at a time)."""
    controller = scenario.controller.build() if controller is None else controller
    filt = scenario.build_filter() if filter is None else filter
    compiled = _compiled(scenario, controller, filt, plant)
    times = scenario.steps + 1
    per_run = PARTICLE_BYTES * getattr(filt, "particles", 0) + 8 * _state_size(scenario.plant if plant is None else plant)  # + the plant's state
    if not histories:
        if compiled:
            return runs * STREAMING_PER_RUN
        return runs * STREAMING_PER_RUN + estimate(scenario, min(runs, chunk), controller=controller, filter=filt, plant=plant)
    robot_steps = runs * times
    during = WORK_COMPILED if compiled else WORK_PYTHON_LOOP  # freed when the loop ends, before
    after = WORK_CONSISTENCY + CONSISTENCY_FIXED / robot_steps if consistency else WORK_METRICS  # the metrics
    return math.ceil(robot_steps * (history_bytes(scenario, controller) + max(during, after)) + runs * per_run)


def _size(n):
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(scenario, runs, *, histories=True, consistency=False, controller=None, filter=None, plant=None,
                 chunk=1000, runs_name="runs", available=None):
    """Raise ``ResourceError`` unless the simulation fits in the memory available; returns the estimate.

    ``runs_name`` is how the message names the runs (``--runs`` on the command line); ``available``
    (bytes) overrides what the system says, for tests.
    """
    if runs > MAX_RUNS:
        raise ResourceError(f"{runs_name} must be at most {MAX_RUNS:.0e}, got {runs}")
    need = estimate(scenario, runs, histories=histories, consistency=consistency, controller=controller, filter=filter,
                    plant=plant, chunk=chunk)
    have = available_memory() if available is None else available
    if have is None or need <= USABLE * have:
        return need
    what = "the histories" if histories else "the metrics"
    advice = ("lower T or the runs, raise dt, or keep the metrics only: the streaming mode, `biotrack run "
              "--metrics-only` (in Python, biotrack.simulate_metrics), needs about "
              f"{_size(estimate(scenario, runs, histories=False, controller=controller, filter=filter))}"
              if histories else "lower the runs, or T for components outside the compiled loop")
    raise ResourceError(
        f"T = {scenario.T:g} s at dt = {scenario.dt:g} s ({scenario.steps} steps) with {runs_name} = {runs} needs "
        f"about {_size(need)} for {what}, more than the {_size(have)} of memory available; {advice}"
    )


def largest_runs(scenario, *, histories=True, consistency=False, available=None):
    """The most runs of ``scenario`` that ``check_memory`` allows on this machine (0 if not one)."""
    have = available_memory() if available is None else available
    if have is None:
        return MAX_RUNS
    low, high = 0, MAX_RUNS  # the estimate grows with the runs: bisect for the last that fits
    while low < high:
        mid = (low + high + 1) // 2
        if estimate(scenario, mid, histories=histories, consistency=consistency) <= USABLE * have:
            low = mid
        else:
            high = mid - 1
    return low
