"""What a tracker keeps of its last calls so that a late reading is fused at the time it was taken.

A camera's frame is processed after the odometry that came since, a localizer's pose arrives a latency
late: the reading's time is before the tracker's last call. The filter goes back to its belief at that
time (the last call at or before it), corrects it with the reading, and runs the filter's part of every
call since again, in order (their predictions with the inputs they had, their corrections): the estimate
is the one the filter would hold had the reading come on time. What was commanded meanwhile stays as it
was (it was sent), and so does the controller's state. This is ``sim.cycle.SensorFusion``'s lagged belief,
for readings at any times: fed a late sensor's readings when they arrive, a tracker gives the simulated
run's estimates.
"""

from typing import NamedTuple


class LateReadingError(ValueError):
    """A reading given to ``Tracker.update`` taken before the calls the tracker keeps: older than its
    ``history``, or from before the filter (re)started. Nothing was changed; the reading can be left out."""


class Call(NamedTuple):
    """One call, as the filter saw it."""

    t: float
    """Its time (s)."""
    u: tuple
    """The input (v, w) the filter predicted with up to t."""
    reading: "tuple | None"
    """(z, sensor, R) of a correction; None for a prediction alone (``predict``, ``command``)."""
    belief: object
    """The filter's state after the call (``Tracker._belief_now``)."""


class History:
    """The calls of the last ``span`` seconds before the latest (and the one before them: the belief a
    reading taken at the span's start goes back to), oldest first."""

    def __init__(self, span: float):
        self.span = span
        self.calls: list[Call] = []

    def clear(self):
        self.calls.clear()

    def add(self, call: Call):
        self.calls.append(call)
        cutoff = call.t - self.span
        drop = 0
        while drop + 1 < len(self.calls) and self.calls[drop + 1].t <= cutoff:
            drop += 1
        del self.calls[:drop]

    def base(self, t: float) -> "int | None":
        """The index of the last call at or before t (a reading taken at t goes after it); None when t is
        before every call kept."""
        for i in range(len(self.calls) - 1, -1, -1):
            if self.calls[i].t <= t:
                return i
        return None
