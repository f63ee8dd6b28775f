"""What a robot's log tells of the robot: how it answers its commands, and what its sensor's errors are.

``identify(dataset)`` fits, from a MRCLAM log (``data.mrclam``: the commands, the landmark readings and
the ground truth), the numbers a biotrack scenario needs to simulate that robot, each with an interval:

**Motion** (commands against the ground truth). The robot is taken to execute (s_v v, s_w w) of the
command sent ``lag`` s before. Over windows of ``WINDOWS`` s starting every ``WINDOW_STRIDE`` s (the
commands held between their stamps, integrated on a ``STEP`` s grid), the heading's change is regressed
on the integrated turn command (s_w, least squares) and the displacement on the integrated forward
command along the true heading (s_v), for each lag of ``LAGS``; the lag is the one whose windows drift
the least (the residuals' sum of squares, each part over its mean square, each window weighted by
1 / its length); a parabola through the best three refines it. (Regressing velocities differentiated
from the ground truth on the commands is biased by the truth's noise: it is not done.) The process noise
per second is the slope of the residuals' mean square against the window's length (least squares with
an intercept, which takes the ground truth's own noise): heading (rad^2/s) and position per axis (m^2/s,
the mean of x and y; the position's residual is taken along the true heading, so the heading's own drift
is not counted twice).

**Sensor** (readings against the ground truth and the map). Each reading's error is its range and
bearing less those of its landmark from the true pose at its stamp. Gross outliers (a wrong landmark, a
bearing off by nearly pi) are the errors beyond ``OUTLIER`` robust spreads (1.4826 x the median absolute
deviation, per range bin for the range) and are counted, not fitted. Of the rest: the bias, range a + b
r (least squares weighted by 1 / the spread's square below) and bearing a constant (the mean); the
spread, in bins of range of equal counts (``RANGE_BINS``), fitted as c + d r by least squares weighted
by the bins' counts, both robust (MAD) and as the standard deviation (which the scenario takes: the
sensor's R is a covariance); the bearing's one spread. The range is the landmark's true one (from the
true pose), not the reading's (binned by the reading's range the errors would be selected on). The
correlation time: for pairs of readings of the same landmark by the same robot (within ``PAIR_BINS``'
last), the correlation of their standardised errors in bins of their time apart, fitted to share exp(-dt
/ tau) (least squares weighted by the pairs' counts; share, in [0, 1], the part of the variance that is
correlated, the rest white; tau 0 when even the shortest bin shows none). The tails: a Student-t degrees
of freedom (maximum likelihood on the grid ``DOFS``, the scale by EM; ``inf``: Gaussian) fitted to the
innovations of that correlated error, (z_j - a z_{j-1}) / sqrt(1 - a^2) of consecutive readings, with a
= share exp(-dt / tau), which is what a Gauss-Markov sensor with Student-t draws (``biotrack.sensors``)
makes heavy-tailed. The clock offset between the camera and the ground truth is the shift of the truth's
time (grid ``SHIFTS``) that makes the bearing errors' robust spread smallest (reported; the errors above
are taken at the stamps as logged). The sensor's rate is the readings a second over the landmarks in
view (within the range and field of view that hold ``COVERAGE`` of the readings) along the true path:
each landmark in view is read that often.

**Intervals**: percentile intervals (``LEVEL``) of a block bootstrap: each robot's log cut into
``BLOCK`` s blocks, the blocks of all the robots drawn with replacement, every value fitted again
(``bootstrap`` draws, fixed seed).

``Identification.scenario(...)`` writes what was fitted as a scenario biotrack runs (``plant``,
``disturbance``, ``noise``, ``sensor``, ``odometry`` and ``filter``; ``scenario_fragment``), and
``table()`` prints it with the intervals.
"""

import json
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from ..geometry import TWO_PI

STEP = 0.01
"""s: the grid the commands are integrated on."""
WINDOWS = (2.0, 4.0, 6.0, 8.0, 10.0)
"""s: the lengths of the dead-reckoning windows."""
WINDOW_STRIDE = 1.0
"""s between the starts of two windows."""
LAGS = np.round(np.arange(0.0, 0.605, 0.02), 2)
"""s: the lags tried."""
TRUTH_GAP = 0.5
"""s: a window over a pause of the ground truth longer than this is left out."""
OUTLIER = 10.0
"""Robust spreads beyond which an error is a gross outlier."""
RANGE_BINS = 8
SHIFTS = np.round(np.arange(-0.2, 0.205, 0.02), 2)
"""s: the clock offsets tried (the truth's time shifted by each)."""
PAIR_BINS = np.array([0.0, 0.15, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0])
"""s: the bins of the time apart of consecutive readings of one landmark."""
MIN_PAIRS = 20
TAUS = np.geomspace(0.01, 300.0, 600)
DOFS = np.concatenate([np.geomspace(2.1, 100.0, 30), [np.inf]])
COVERAGE = 0.995
"""The fraction of the readings within the sensor's range and field of view."""
BLOCK = 60.0
"""s: the bootstrap's blocks."""
BOOTSTRAP = 200
LEVEL = 0.90
SEED = 0


@dataclass(frozen=True)
class Fitted:
    """A fitted value with its interval (``low``, ``high``: the bootstrap's percentiles)."""

    name: str
    value: float
    low: float
    high: float
    unit: str
    meaning: str


# ---- the log's pieces, on a grid -------------------------------------------------------------


@dataclass
class _Motion:
    """Per window (over every robot): the truth's heading change and displacement (complex), and for
    each lag the integrated turn command and forward command along the true heading."""

    dtheta: np.ndarray
    dpos: np.ndarray
    turn: np.ndarray  # (lags, windows)
    forward: np.ndarray  # (lags, windows), complex
    length: np.ndarray
    block: np.ndarray

    @property
    def products(self):
        """(6, lags, windows): turn dtheta, turn^2, Re(conj(forward) dpos), |forward|^2, dtheta^2, |dpos|^2."""
        if not hasattr(self, "_products"):
            theta2 = np.broadcast_to(self.dtheta**2, self.turn.shape)
            pos2 = np.broadcast_to(np.abs(self.dpos) ** 2, self.turn.shape)
            self._products = np.array([self.turn * self.dtheta, self.turn**2, (np.conj(self.forward) * self.dpos).real,
                                       np.abs(self.forward) ** 2, theta2, pos2])
        return self._products


@dataclass
class _Sensor:
    """Per reading: its stamp, its landmark's true range and bearing (from the true pose: the regressor
    of the range's bias and spread, never the reading's own, which would select on its error), its
    errors, landmark, robot and block; the map, and the true poses the landmarks in view are counted on."""

    t: np.ndarray
    range: np.ndarray
    bearing_error: np.ndarray  # (shifts, readings): the bearing error at each clock shift
    range_error: np.ndarray
    bearing: np.ndarray
    subject: np.ndarray
    robot: np.ndarray
    block: np.ndarray
    landmarks: np.ndarray = None  # the map (L, 2)
    coverage_poses: list = field(default_factory=list)  # per robot: the true poses at 1 s
    coverage_weights: list = field(default_factory=list)  # per robot: each of those poses' weight (its block's count)


def _heading(g):
    return np.unwrap(g[:, 3])


def _motion(log, robot_index, block_of):
    """The windows of one robot's log (``_Motion`` fields as arrays)."""
    c, g = log.commands, log.groundtruth
    t0, t1 = max(c[0, 0], g[0, 0]) + LAGS[-1], min(c[-1, 0], g[-1, 0])
    if t1 - t0 < WINDOWS[0] + STEP:
        return None
    grid = np.arange(t0, t1, STEP)
    theta = np.interp(grid, g[:, 0], _heading(g))
    pos = np.interp(grid, g[:, 0], g[:, 1]) + 1j * np.interp(grid, g[:, 0], g[:, 2])
    along = np.exp(1j * theta)
    gap = np.diff(g[:, 0]) > TRUTH_GAP  # the truth's pauses, as grid spans
    bad = np.zeros(grid.size + 1, dtype=int)
    for lo, hi in zip(g[:-1, 0][gap], g[1:, 0][gap]):
        i, j = np.searchsorted(grid, [lo, hi])
        bad[i] += 1
        bad[j] -= 1
    bad = np.cumsum(bad)[:-1] > 0
    bad_count = np.concatenate([[0], np.cumsum(bad)])
    shift = np.round(LAGS / STEP).astype(int)  # the lags in grid steps
    before = np.arange(-shift[-1], 0) * STEP + t0
    k = np.clip(np.searchsorted(c[:, 0], np.concatenate([before, grid]), side="right") - 1, 0, len(c) - 1)  # the command held
    v, w = c[k, 1], c[k, 2]
    turn, forward = [], []
    for n in shift:
        lagged = slice(shift[-1] - n, shift[-1] - n + grid.size)
        turn.append(np.concatenate([[0.0], np.cumsum(w[lagged]) * STEP]))
        forward.append(np.concatenate([[0.0], np.cumsum(v[lagged] * along) * STEP]))
    turn, forward = np.array(turn), np.array(forward)
    stride = int(round(WINDOW_STRIDE / STEP))
    out = {"dtheta": [], "dpos": [], "turn": [], "forward": [], "length": [], "block": []}
    for length in WINDOWS:
        n = int(round(length / STEP))
        a = np.arange(0, grid.size - n, stride)
        b = a + n
        ok = bad_count[b + 1] - bad_count[a] == 0
        a, b = a[ok], b[ok]
        out["dtheta"].append(theta[b] - theta[a])
        out["dpos"].append(pos[b] - pos[a])
        out["turn"].append(turn[:, b] - turn[:, a])
        out["forward"].append(forward[:, b] - forward[:, a])
        out["length"].append(np.full(a.size, length))
        out["block"].append(block_of(robot_index, grid[a]))
    return {k: np.concatenate(v, axis=-1) for k, v in out.items()}


def _sensor(dataset, log, robot_index, block_of):
    marks = {int(s): (x, y) for s, x, y in dataset.landmarks[:, :3]}
    r = log.readings
    g = log.groundtruth
    inside = (r[:, 0] >= g[0, 0] + SHIFTS[-1]) & (r[:, 0] <= g[-1, 0] - SHIFTS[-1])
    r = r[inside]
    landmark = np.array([marks[int(s)] for s in r[:, 1]]).reshape(-1, 2)
    theta = _heading(g)
    errors, expected = {}, {}
    for shift in SHIFTS:
        t = r[:, 0] + shift
        x, y, th = np.interp(t, g[:, 0], g[:, 1]), np.interp(t, g[:, 0], g[:, 2]), np.interp(t, g[:, 0], theta)
        dx, dy = landmark[:, 0] - x, landmark[:, 1] - y
        expected[shift] = np.hypot(dx, dy), _wrap(np.arctan2(dy, dx) - th)
        errors[shift] = (r[:, 2] - expected[shift][0], _wrap(r[:, 3] - expected[shift][1]))
    at = np.arange(g[0, 0], g[-1, 0], 1.0)
    poses = np.column_stack([np.interp(at, g[:, 0], g[:, 1]), np.interp(at, g[:, 0], g[:, 2]), np.interp(at, g[:, 0], theta)])
    return {
        "t": r[:, 0], "range": expected[0.0][0], "bearing": expected[0.0][1], "subject": r[:, 1].astype(int),
        "range_error": errors[0.0][0], "bearing_error": np.array([errors[s][1] for s in SHIFTS]),
        "robot": np.full(len(r), robot_index), "block": block_of(robot_index, r[:, 0]), "poses": poses,
    }


def _wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


# ---- the fits, each with weights (the bootstrap's counts) ------------------------------------


def _fit_motion(m, w):
    """s_v, s_w, lag and the process noise per second, each window weighted by ``w`` (its count)."""
    wl = w / m.length
    sums = np.einsum("plw,w->pl", m.products, wl)  # (6, lags): the weighted sums of each window's products
    turn_theta, turn2, forward_pos, forward2, theta2, pos2 = sums
    sw = turn_theta / np.maximum(turn2, 1e-300)
    sv = forward_pos / np.maximum(forward2, 1e-300)
    ss_theta = theta2 - 2 * sw * turn_theta + sw**2 * turn2  # the residuals' sums of squares
    ss_pos = pos2 - 2 * sv * forward_pos + sv**2 * forward2
    cost = ss_theta / max(ss_theta[0], 1e-300) + ss_pos / max(ss_pos[0], 1e-300)
    i = int(np.argmin(cost))
    lag = LAGS[i]
    if 0 < i < len(LAGS) - 1:  # the parabola through the best three
        c0, c1, c2 = cost[i - 1:i + 2]
        curvature = c0 - 2 * c1 + c2
        if curvature > 0:
            lag = LAGS[i] + 0.5 * (c0 - c2) / curvature * (LAGS[1] - LAGS[0])
    q = {}
    e_theta = m.dtheta - sw[i] * m.turn[i]
    e_pos = m.dpos - sv[i] * m.forward[i]
    for name, squares in (("q_heading", e_theta**2), ("q_position", 0.5 * np.abs(e_pos) ** 2)):
        lengths = np.array(WINDOWS)
        means = np.array([np.average(squares[m.length == L], weights=w[m.length == L]) if w[m.length == L].sum() > 0 else np.nan
                          for L in lengths])
        ok = np.isfinite(means)
        q[name] = float(np.polyfit(lengths[ok], means[ok], 1)[0]) if ok.sum() >= 2 else math.nan
    return {"s_v": float(sv[i]), "s_w": float(sw[i]), "lag": float(lag), **q}


def _weighted_median(x, w):
    order = np.argsort(x)
    x, c = x[order], np.cumsum(w[order])
    return float(x[np.searchsorted(c, 0.5 * c[-1])]) if c[-1] > 0 else math.nan


def _mad(x, w):
    return 1.4826 * _weighted_median(np.abs(x - _weighted_median(x, w)), w)


def _bins(r, w):
    """Edges of ``RANGE_BINS`` bins of range holding equal weights."""
    order = np.argsort(r)
    c = np.cumsum(w[order])
    edges = [r[order][np.searchsorted(c, q * c[-1])] for q in np.linspace(0, 1, RANGE_BINS + 1)[1:-1]]
    return np.concatenate([[-np.inf], edges, [np.inf]])


def _line(x, y, w):
    """(a, b) of y = a + b x, weighted least squares."""
    ok = (w > 0) & np.isfinite(y)
    if ok.sum() < 2:
        return math.nan, math.nan
    b, a = np.polyfit(x[ok], y[ok], 1, w=np.sqrt(w[ok]))
    return float(a), float(b)


def _spread_by_range(r, e, w, robust):
    """c, d of the errors' spread c + d r: per bin of range, the robust spread (MAD) or the standard
    deviation, fitted by least squares weighted by the bins' counts."""
    edges = _bins(r, w)
    which = np.digitize(r, edges) - 1
    centre, spread, count = [], [], []
    for k in range(RANGE_BINS):
        sel = (which == k) & (w > 0)
        if w[sel].sum() < 10:
            continue
        centre.append(np.average(r[sel], weights=w[sel]))
        spread.append(_mad(e[sel], w[sel]) if robust else math.sqrt(np.average(e[sel] ** 2, weights=w[sel])))
        count.append(w[sel].sum())
    return _line(np.array(centre), np.array(spread), np.array(count))


def _correlation(pairs_dt, zi, zj, w):
    """(share, tau) of rho(dt) = share exp(-dt / tau) fitted to the correlation of (zi, zj) in bins of
    their time apart dt (least squares weighted by the pairs' counts; share in [0, 1], the part of the
    error's variance that is correlated, the rest white)."""
    which = np.digitize(pairs_dt, PAIR_BINS) - 1
    bins = len(PAIR_BINS) - 1

    def total(x):
        return np.bincount(which, weights=w * x, minlength=bins)[:bins]

    count = total(np.ones_like(zi))
    with np.errstate(invalid="ignore", divide="ignore"):
        dt = total(pairs_dt) / count
        rho = total(zi * zj) / np.sqrt(total(zi**2) * total(zj**2))
    kept = count >= MIN_PAIRS
    dt, rho, count = dt[kept], rho[kept], count[kept]
    if dt.size == 0:
        return math.nan, math.nan
    if rho[0] <= 0:
        return 0.0, 0.0
    model = np.exp(-dt[None, :] / TAUS[:, None])
    share = np.clip((count * rho * model).sum(1) / (count * model**2).sum(1), 0.0, 1.0)
    cost = (count * (rho - share[:, None] * model) ** 2).sum(1)
    k = int(np.argmin(cost))
    return (0.0, 0.0) if TAUS[k] <= TAUS[0] else (float(share[k]), float(TAUS[k]))


def _student_dof(u, w):
    """The degrees of freedom (``DOFS``) of a zero-mean Student-t that fits u best (maximum likelihood,
    the scale by EM for each, every dof at once)."""
    from scipy.special import gammaln

    u, w = u[w > 0], w[w > 0]
    total = w.sum()
    if total <= 0:
        return math.nan
    nu = DOFS[:-1, None]
    u2 = (u**2)[None, :]
    s2 = np.full((nu.shape[0], 1), (w * u**2).sum() / total)
    for _ in range(12):
        s2 = (w * (nu + 1) / (nu + u2 / s2) * u2).sum(1, keepdims=True) / total
    ll = (total * (gammaln((nu + 1) / 2) - gammaln(nu / 2) - 0.5 * np.log(nu * math.pi * s2))
          - (nu + 1) / 2 * (w * np.log1p(u2 / (nu * s2))).sum(1, keepdims=True))[:, 0]
    gauss = (w * u**2).sum() / total
    ll = np.append(ll, -0.5 * total * (1 + math.log(TWO_PI * gauss)))
    return float(DOFS[int(np.argmax(ll))])


def _fit_sensor(s, w, pairs):
    """Every sensor value, each reading weighted by ``w``."""
    out = {}
    spread = np.array([_mad(s.bearing_error[k], w) for k in range(len(SHIFTS))])
    k = int(np.argmin(spread))
    offset = SHIFTS[k]
    if 0 < k < len(SHIFTS) - 1:
        c0, c1, c2 = spread[k - 1:k + 2]
        if c0 - 2 * c1 + c2 > 0:
            offset = SHIFTS[k] + 0.5 * (c0 - c2) / (c0 - 2 * c1 + c2) * (SHIFTS[1] - SHIFTS[0])
    out["clock_offset"] = float(offset)
    er, eb = s.range_error, s.bearing_error[list(SHIFTS).index(0.0)]
    # gross outliers: beyond OUTLIER robust spreads (the range's per bin of range)
    edges = _bins(s.range, w)
    which = np.digitize(s.range, edges) - 1
    gross = np.zeros(er.size, dtype=bool)
    for b in range(RANGE_BINS):
        sel = which == b
        if w[sel].sum() > 0:
            gross[sel] = np.abs(er[sel] - _weighted_median(er[sel], w[sel])) > OUTLIER * _mad(er[sel], w[sel])
    gross |= np.abs(eb - _weighted_median(eb, w)) > OUTLIER * _mad(eb, w)
    out["outliers"] = float(w[gross].sum() / w.sum())
    good = w * ~gross
    a, b = _line(s.range, er, good)
    for _ in range(2):  # the bias weighted by 1 / the spread's square, the spread about that bias
        dr = er - (a + b * s.range)
        c, d = _spread_by_range(s.range, dr, good, robust=False)
        a, b = _line(s.range, er, good / np.maximum(c + d * s.range, 1e-3) ** 2)
    out["range_bias_a"], out["range_bias_b"] = a, b
    out["bearing_bias"] = float(np.average(eb, weights=good))
    dr, db = er - (a + b * s.range), eb - out["bearing_bias"]
    out["range_spread_c"], out["range_spread_d"] = _spread_by_range(s.range, dr, good, robust=True)
    out["range_std_c"], out["range_std_d"] = _spread_by_range(s.range, dr, good, robust=False)
    out["bearing_spread"] = _mad(db, good)
    out["bearing_std"] = math.sqrt(np.average(db**2, weights=good))
    zr = dr / np.maximum(out["range_std_c"] + out["range_std_d"] * s.range, 1e-9)
    zb = db / out["bearing_std"]
    (i, j, dt), (ia, ja, dta) = pairs
    pw, pwa = np.minimum(good[i], good[j]), np.minimum(good[ia], good[ja])
    dofs = {}
    for name, z in (("range", zr), ("bearing", zb)):
        share, tau = _correlation(dta, z[ia], z[ja], pwa)
        out[f"tau_{name}"], out[f"share_{name}"] = tau, share
        a_ = share * np.exp(-dt / tau) if tau > 0 else np.zeros_like(dt)  # the best guess of z_j from z_i
        innovation = (z[j] - a_ * z[i]) / np.sqrt(np.maximum(1 - a_**2, 1e-12))
        dofs[name] = innovation
        out[f"dof_{name}"] = _student_dof(innovation, pw)
    out["dof"] = _student_dof(np.concatenate([dofs["range"] / _rms(dofs["range"], pw), dofs["bearing"] / _rms(dofs["bearing"], pw)]),
                              np.concatenate([pw, pw]))
    # the sensor's reach, and how often each landmark in view is read
    r_ok, b_ok = s.range[good > 0], np.abs(s.bearing[good > 0])
    out["max_range"] = float(np.quantile(r_ok, COVERAGE))
    out["field_of_view"] = float(min(2 * np.quantile(b_ok, COVERAGE), TWO_PI))
    out["rate"] = _rate(s, good, out["max_range"], out["field_of_view"])
    return out


def _rms(x, w):
    return math.sqrt(np.average(x**2, weights=w)) if w.sum() > 0 else 1.0


def _rate(s, good, max_range, fov):
    """Readings a second per landmark in view: the good readings over the landmark-seconds in view
    along the true path (the poses at 1 s of each robot, weighted as their blocks are)."""
    marks = s.landmarks
    in_view = 0.0
    for poses, weights in zip(s.coverage_poses, s.coverage_weights):
        dx = marks[None, :, 0] - poses[:, None, 0]
        dy = marks[None, :, 1] - poses[:, None, 1]
        bearing = _wrap(np.arctan2(dy, dx) - poses[:, None, 2])
        seen = (np.hypot(dx, dy) <= max_range) & (np.abs(bearing) <= 0.5 * fov)
        in_view += (weights * seen.sum(1)).sum()
    return float(good.sum() / in_view) if in_view > 0 else math.nan


# ---- the result -------------------------------------------------------------------------------

MEANINGS = {
    "s_v": ("", "forward speed scale s_v"),
    "s_w": ("", "turn rate scale s_w"),
    "lag": ("s", "command lag"),
    "q_heading": ("rad^2/s", "heading noise per second"),
    "q_position": ("m^2/s", "position noise /s, per axis"),
    "clock_offset": ("s", "camera clock offset"),
    "range_bias_a": ("m", "range bias a (+ b r)"),
    "range_bias_b": ("m/m", "range bias b"),
    "bearing_bias": ("rad", "bearing bias"),
    "range_spread_c": ("m", "range robust spread c (+ d r)"),
    "range_spread_d": ("m/m", "range robust spread d"),
    "range_std_c": ("m", "range std c (+ d r)"),
    "range_std_d": ("m/m", "range std d"),
    "bearing_spread": ("rad", "bearing robust spread"),
    "bearing_std": ("rad", "bearing std"),
    "outliers": ("", "gross outliers (fraction)"),
    "tau_range": ("s", "range correlation time"),
    "share_range": ("", "range correlated share"),
    "tau_bearing": ("s", "bearing correlation time"),
    "share_bearing": ("", "bearing correlated share"),
    "dof_range": ("", "range Student-t dof"),
    "dof_bearing": ("", "bearing Student-t dof"),
    "dof": ("", "joint Student-t dof"),
    "max_range": ("m", f"max range ({COVERAGE:.1%})"),
    "field_of_view": ("rad", f"field of view ({COVERAGE:.1%})"),
    "rate": ("Hz", "rate per landmark in view"),
}
"""Each fitted value's unit and what it is, in the table's order."""


@dataclass(frozen=True)
class Identification:
    """What ``identify`` fitted: ``values`` {name: ``Fitted``} (``MEANINGS``' names and order), the
    robots it used, the landmark map, and counts (readings, gross outliers, windows, blocks, draws)."""

    values: dict
    robots: tuple
    landmarks: np.ndarray
    counts: dict
    source: str = ""

    def __getitem__(self, name):
        return self.values[name].value

    def to_dict(self):
        """{name: {"value", "low", "high", "unit"}} and the counts."""
        return {"robots": list(self.robots), "counts": dict(self.counts), "level": LEVEL,
                "values": {k: {"value": f.value, "low": f.low, "high": f.high, "unit": f.unit} for k, f in self.values.items()}}

    @property
    def correlation_time(self):
        """The one correlation time a biotrack sensor takes: that of the part whose error moves the
        position more at the median range (the range's spread against the range times the bearing's)."""
        r = self.counts["median_range"]
        range_part = self["range_std_c"] + self["range_std_d"] * r
        return self["tau_range"] if range_part >= r * self["bearing_std"] else self["tau_bearing"]

    def scenario_fragment(self, dt=0.01):
        """The sections of a scenario that make biotrack's robot and sensor this one's (``dt`` the
        control step the lag is counted in):

        - ``plant``: the limited plant, its ``latency`` the lag in steps (no limit: the log shows none);
        - ``disturbance``: the command scales as a true geometry, ``wheel_radius_error`` = s_v - 1 and
          ``track_width_error`` = s_v / s_w - 1 (so the plant executes s_v v, s_w w: ``plants.kinematic``),
          and ``measurement_dof`` the tails' dof (0 where Gaussian);
        - ``noise.Q``: the process noise per step, [q_pos, q_pos, q_heading] dt;
        - ``sensor``: the landmarks of the map, R = [c^2, bearing std^2] and ``range_std_slope`` d of the
          range's standard deviation c + d r, the correlation time, rate, range and field of view;
        - ``odometry`` and ``filter``: a UKF that predicts with the command as this robot executes it
          (``filter.input = "odometry"``: the plant's lagged command, scaled by s_v, s_w), its Q the
          above, its R the range's variance at the readings' median range (a filter's R does not grow
          with the range) and the bearing's, and a gate at ``GATE`` (the readings' tails are heavy).
          The sensor's bias, the gross outliers and the clock offset have no scenario key: they are in
          the table only.
        """
        v = self.__getitem__
        dof = v("dof")
        if not (math.isfinite(dof) and dof < 100):
            dof = 0.0
        q = [v("q_position") * dt, v("q_position") * dt, v("q_heading") * dt]
        return {
            "plant": {"type": "limited", "latency": int(round(v("lag") / dt))},
            "disturbance": {"wheel_radius_error": _round(v("s_v") - 1.0), "track_width_error": _round(v("s_v") / v("s_w") - 1.0),
                            "measurement_dof": _round(dof)},
            "noise": {"Q": [_round(max(x, 0.0)) for x in q], "R": 0.0},
            "sensor": {"type": "landmarks", "landmarks": [[_round(x), _round(y)] for x, y in self.landmarks],
                       "R": [_round(max(v("range_std_c"), 1e-4) ** 2), _round(v("bearing_std") ** 2)],
                       "range_std_slope": _round(max(v("range_std_d"), 0.0)), "correlation_time": _round(self.correlation_time),
                       "rate": _round(min(v("rate"), 1.0 / dt)), "max_range": _round(v("max_range")),
                       "field_of_view": _round(v("field_of_view"))},
            "odometry": {"scale": [_round(v("s_v")), _round(v("s_w"))]},
            "filter": {"type": "ukf", "input": "odometry", "R": [_round(self.range_std_at_median**2), _round(v("bearing_std") ** 2)],
                       "gate_probability": GATE},
        }

    @property
    def range_std_at_median(self):
        """The range's standard deviation c + d r at the readings' median range (m): the filter's, whose
        R does not grow with the range."""
        return self["range_std_c"] + self["range_std_d"] * self.counts["median_range"]

    def scenario(self, path="circle", name=None, dt=0.01):
        """A whole scenario (a TOML document, checked) of the thesis's ``path`` ("circle": Fig. 4.7's,
        "line": Fig. 4.1's) slowed to ``SPEED`` on this robot (``PATHS``): the thesis's scenario, its
        reference, start and horizon as ``PATHS`` says, with ``scenario_fragment``'s sections."""
        from ..scenario import Scenario, read_document

        if path not in PATHS:
            raise ValueError(f"path must be one of {', '.join(PATHS)}, got {path!r}")
        thesis, place = PATHS[path]
        doc = read_document("scenarios", "scenario", thesis)[1]
        centre = np.round(0.5 * (self.landmarks.min(0) + self.landmarks.max(0)), 3)
        reference, start, T = place(centre)
        doc.update(name=name or f"create-{path}", T=T, dt=dt, start=start, reference=reference,
                   description=f"Thesis {PATH_FIGURES[path]} slowed to {SPEED:g} m/s, on the robot and camera identified from "
                               f"{self.source or 'a log'} (robots {_numbers(self.robots)}) by biotrack identify")
        doc.update(self.scenario_fragment(dt))
        doc["disturbance"].update(start_std=[0.02, 0.02, 0.02])
        Scenario.from_dict(doc, source=repr(doc["name"]))  # checked whole
        return doc

    def to_toml(self, doc):
        """``doc`` (a scenario) as TOML, after a header of comments: the table's values (with those no key
        takes: the bias, the outliers, the clock offset)."""
        pct = f"{LEVEL:.0%}"
        lines = [f"# Identified by biotrack identify from {self.source or 'a log'}, robots {_numbers(self.robots)}",
                 f"# (value [{pct} interval of a block bootstrap], unit): the sections below take most of them; the",
                 "# sensor's bias, its gross outliers and the clock offset have no key and are noted here only."]
        for f in self.values.values():
            lines.append(f"#   {f.name:15s} {_show(f.value):>9s} [{_show(f.low)} .. {_show(f.high)}] {f.unit}")
        text = "\n".join(lines) + "\n\n" + _toml(doc)
        assert tomllib.loads(text) == doc, "the TOML written reads back as the scenario"
        return text

    def table(self):
        """The fitted values with their intervals, as a table of at most 80 columns."""
        from ..report.console import table

        pct = f"{LEVEL:.0%}"
        t = table(f"{self.source or 'the log'}, robots {_numbers(self.robots)}: {pct} intervals, block bootstrap",
                  ("value", "fitted", f"{pct} interval", "unit"), numeric=("fitted", f"{pct} interval"),
                  whole=("fitted", f"{pct} interval", "unit"))
        for f in self.values.values():
            t.add_row(f.meaning, _show(f.value), f"{_show(f.low)} .. {_show(f.high)}", f.unit)
        c = self.counts
        t.caption = (f"{c['readings']} readings ({c['outliers']} gross), {c['windows']} windows, "
                     f"{c['blocks']} blocks of {BLOCK:g} s, {c['draws']} draws")
        return t


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _toml(doc):
    """A scenario document (top-level values, then one level of tables) as TOML, lists on one line."""
    top = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"\n[{k}]\n" + "\n".join(f"{key} = {_toml_value(x)}" for key, x in v.items()) for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"


GATE = 0.999
"""The written filter's gate probability (``filter.gate_probability``)."""
SPEED = 0.08
"""m/s: the speed the thesis's paths are slowed to (the MRCLAM Creates drive at 0.09 m/s at most)."""


def _circle_path(centre):
    """Fig. 4.7's circle (radius 1, from 0.8 m inside it, heading 0) about the map's centre, at SPEED,
    for the thesis's 1.6 laps."""
    reference = {"type": "circle", "centre": [float(centre[0]), float(centre[1])], "radius": 1.0, "rate": SPEED, "phase": 0.0,
                 "direction": "ccw"}
    return reference, [float(centre[0]), round(float(centre[1]) - 0.8, 3), 0.0], 10.0 / SPEED


def _line_path(centre):
    """Fig. 4.1's line (from 1.5 m beside it, heading along it) through the map's centre along y, at SPEED,
    for 90 s (7.2 m)."""
    x, y = float(centre[0]), round(float(centre[1]) - 3.5, 3)
    reference = {"type": "line", "start": [x, y], "heading": math.pi / 2, "speed": SPEED}
    return reference, [round(x + 1.5, 3), y, math.pi / 2], 90.0


PATHS = {"circle": ("circle-1", _circle_path), "line": ("line-4", _line_path)}
"""path -> (the thesis's scenario whose controller it keeps, where its reference goes on the map)."""
PATH_FIGURES = {"circle": "Fig. 4.7's circle", "line": "Fig. 4.1's line"}


def _numbers(numbers):
    """1, 2, 3, 5 as "1-3, 5"."""
    runs, out = [], []
    for n in sorted(numbers):
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    for run in runs:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 2 else ", ".join(map(str, run)))
    return ", ".join(out)


def _round(x):
    return float(f"{x:.4g}")


def _show(x):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


# ---- the fit ----------------------------------------------------------------------------------


def identify(dataset, robots=None, bootstrap=BOOTSTRAP, seed=SEED, progress=None):
    """Fit the robot and its sensor from ``dataset`` (a ``mrclam.Dataset``), over the robots numbered
    in ``robots`` (None: all), with ``bootstrap`` block-bootstrap draws (0: no interval) from ``seed``.
    Returns an ``Identification``."""
    from ..runtime.progress import progress_bar

    logs = dataset.robots if robots is None else [dataset.robot(n) for n in robots]
    if not logs:
        raise ValueError("identify needs at least one robot")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise ValueError(f"bootstrap must be a number of draws >= 0, got {bootstrap!r}")
    starts = [min(log.commands[0, 0], log.groundtruth[0, 0]) for log in logs]
    spans = [max(log.commands[-1, 0], log.groundtruth[-1, 0]) - s for log, s in zip(logs, starts)]
    per_robot = [max(1, int(math.ceil(span / BLOCK))) for span in spans]
    first = np.concatenate([[0], np.cumsum(per_robot)])

    def block_of(i, t):
        return first[i] + np.clip(((np.asarray(t) - starts[i]) // BLOCK).astype(int), 0, per_robot[i] - 1)

    parts = [_motion(log, i, block_of) for i, log in enumerate(logs)]
    parts = [p for p in parts if p is not None and p["length"].size]
    if not parts:
        raise ValueError("identify: no window of the commands against the ground truth: the logs are too short")
    m = _Motion(**{k: np.concatenate([p[k] for p in parts], axis=-1) for k in parts[0]})
    readings = [_sensor(dataset, log, i, block_of) for i, log in enumerate(logs)]
    s = _Sensor(**{k: np.concatenate([p[k] for p in readings], axis=-1) for k in readings[0] if k != "poses"})
    if s.t.size < 50:
        raise ValueError(f"identify: {s.t.size} landmark readings within the ground truth's span; at least 50 are needed")
    s.coverage_poses = [p["poses"] for p in readings]
    s.landmarks = dataset.landmark_map
    pose_blocks = [block_of(i, np.arange(p["poses"].shape[0]) + logs[i].groundtruth[0, 0]) for i, p in enumerate(readings)]
    pairs = _pairs(s, consecutive=True), _pairs(s, consecutive=False)
    blocks = int(first[-1])

    def fit(counts):
        s.coverage_weights = [counts[b] for b in pose_blocks]
        return {**_fit_motion(m, counts[m.block].astype(float)), **_fit_sensor(s, counts[s.block].astype(float), pairs)}

    point = fit(np.ones(blocks))
    draws = []
    rng = np.random.default_rng(seed)
    with progress_bar(progress, "bootstrap", bootstrap) as done:
        for b in range(bootstrap):
            counts = np.bincount(rng.integers(0, blocks, blocks), minlength=blocks).astype(float)
            draws.append(fit(counts))
            done(b)
    values = {}
    for key, (unit, meaning) in MEANINGS.items():
        sample = np.array([d[key] for d in draws], dtype=float)
        sample = sample[~np.isnan(sample)]
        if sample.size:
            low, high = np.quantile(sample, [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
        else:
            low = high = math.nan
        values[key] = Fitted(key, float(point[key]), float(low), float(high), unit, meaning)
    gross = int(round(point["outliers"] * s.t.size))
    counts = {"readings": int(s.t.size), "outliers": gross, "windows": int(m.length.size), "blocks": blocks, "draws": bootstrap,
              "median_range": float(np.median(s.range))}
    source = dataset.path.name if getattr(dataset, "path", None) is not None else ""
    return Identification(values, tuple(log.number for log in logs), dataset.landmark_map, counts, source)


def _pairs(s, consecutive):
    """(i, j, dt): readings of one landmark by one robot, j after i: the next one (``consecutive``) or
    every one within the last bin of ``PAIR_BINS``."""
    order = np.lexsort((s.t, s.subject, s.robot))
    out = []
    for gap in range(1, order.size):
        i, j = order[:-gap], order[gap:]
        same = (s.robot[i] == s.robot[j]) & (s.subject[i] == s.subject[j]) & (s.t[j] - s.t[i] <= PAIR_BINS[-1])
        if not same.any():
            break
        out.append((i[same], j[same]))
        if consecutive:
            break
    i, j = (np.concatenate(parts) for parts in zip(*out)) if out else (np.zeros(0, int), np.zeros(0, int))
    dt = s.t[j] - s.t[i]
    keep = dt > 0
    return i[keep], j[keep], dt[keep]
