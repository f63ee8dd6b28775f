"""Figures of the reproduction report, drawn with matplotlib's object API (no pyplot, no global state).

matplotlib is imported inside the functions, so importing ``biotrack.report`` does not pull it in.
Every figure keeps its legend outside the axes (below them), so no legend covers data. Files are
written without timestamps (PNG and SVG), so a rerun gives the same figures.
"""

import re
from dataclasses import dataclass

import numpy as np

CONTROLLER_COLOURS = {
    "backstepping": "#d62728",
    "bioinspired": "#1f77b4",
    "sliding_mode": "#9467bd",
    "sliding_mode_layer": "#8c564b",
    "feedback_linearization": "#e377c2",
    "mpc": "#17becf",
}
"""One colour per controller (by suite name or ``controller.type``), in every figure of biotrack."""
COLOURS = {**CONTROLLER_COLOURS, "without filter": "#ff7f0e", "with UKF": "#2ca02c"}
_EXTRA = ("#bcbd22", "#7f7f7f", "#aec7e8", "#ffbb78", "#98df8a")


def colour(label, index=0):
    """The colour of a trace: its label's own, else that of the controller its label names (the longest
    name found in it: "ellipse, bioinspired" is bioinspired's blue), else one of the extra colours."""
    if label in COLOURS:
        return COLOURS[label]
    named = [name for name in COLOURS if re.search(rf"(?<![a-z_]){name}(?![a-z_])", label)]
    return COLOURS[max(named, key=len)] if named else _EXTRA[index % len(_EXTRA)]


@dataclass(frozen=True)
class Trace:
    """One simulation drawn in a figure: its legend label, its result, which run, what to show.

    ``measurement`` adds the raw measurements z, ``estimate`` the filter's estimate; ``style`` is the
    line style (to tell apart traces of one controller, which share its colour).
    """

    label: str
    result: object
    measurement: bool = False
    estimate: bool = False
    run: int = 0
    style: str = "-"


@dataclass(frozen=True)
class Zoom:
    """A close-up of the position panel: the window of half-widths dx, dy (m) around the last trace's
    robot and the reference at time t (s), wider where the two are further apart. A figure with a close-up also shows each loop's distance to the reference and
    its estimation error over time: where loops are compared, what differs between them."""

    t: float
    dx: float
    dy: float


def _figure(width, height):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained", dpi=110)


def _legend_below(fig, axes, ncol=4):
    """One legend for the whole figure, outside and below the panels (it never covers a curve): the
    reference and the start first, then the robots, the estimates, the measurements and the rest, each
    kind in the order drawn."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    kinds = ("reference", "robot start", ": robot", ": estimate", "measurement z")
    rank = [next((k for k, kind in enumerate(kinds) if kind in lab), len(kinds)) for lab in labels]
    order = sorted(range(len(labels)), key=lambda i: rank[i])
    handles, labels = [handles[i] for i in order], [labels[i] for i in order]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(ncol, len(labels)), frameon=False)


def label_points(ax, points, labels, avoid=(), fontsize=6, color="C3"):
    """Label each of ``points`` ((x, y) in data coordinates) with its text, no label covering another, a
    labelled point or one of ``avoid``: each takes the first free place on rings of growing distance
    around its point, a thin line to its point once it stands off, on a pale ground that keeps it legible
    over a line. Call it once the axes' limits and scales are set."""
    fig = ax.figure
    fig.draw_without_rendering()  # the layout as it will be drawn: data to pixels
    px = fig.dpi / 72  # pixels a point
    xy = ax.transData.transform(np.asarray(points, dtype=float).reshape(-1, 2))
    others = ax.transData.transform(np.asarray(avoid, dtype=float).reshape(-1, 2))
    h = fontsize * 1.2 * px
    taken = [(x - 3 * px, y - 3 * px, x + 3 * px, y + 3 * px) for x, y in [*xy, *others]]  # the markers
    for (x, y), text in zip(xy, labels):
        w = 0.7 * fontsize * len(text) * px
        for ring in range(12):
            r = (3 + 6 * ring) * px
            spots = [(r, r), (r, -r - h), (-r - w, r), (-r - w, -r - h), (r, -h / 2), (-r - w, -h / 2), (-w / 2, r), (-w / 2, -r - h)]
            free = [(dx, dy) for dx, dy in spots
                    if not any(x + dx < b[2] and b[0] < x + dx + w and y + dy < b[3] and b[1] < y + dy + h for b in taken)]
            if free:
                break
        dx, dy = free[0] if free else spots[0]
        taken.append((x + dx, y + dy, x + dx + w, y + dy + h))
        ax.annotate(text, ax.transData.inverted().transform((x, y)), xytext=(dx / px, dy / px), textcoords="offset points",
                    ha="left", va="bottom", fontsize=fontsize, color=color, annotation_clip=False,
                    bbox=dict(boxstyle="square,pad=0.05", fc="white", ec="none", alpha=0.75),
                    arrowprops=dict(arrowstyle="-", lw=0.4, color=color, shrinkA=0, shrinkB=2) if ring else None)


def _widths(traces):
    """Line widths, the first trace widest: a later trace drawn on an earlier one leaves it visible as a
    halo where the two coincide (two loops that command the same speed)."""
    n = len(traces)
    return [1.2 + 1.3 * (n - 1 - i) for i in range(n)]


def _positions(ax, traces, widths, labelled=True, estimates=True):
    """Reference, measurements, robots and estimates of every trace in one position axis."""
    first = traces[0].result
    ax.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1.2, label="reference", zorder=4)
    for i, (tr, lw) in enumerate(zip(traces, widths)):
        r, c = tr.result, colour(tr.label, i)
        alpha = 0.55 if lw > 2 else 1.0
        ax.plot(r.true_pose[tr.run, :, 0], r.true_pose[tr.run, :, 1], color=c, ls=tr.style, lw=lw, alpha=alpha,
                label=f"{tr.label}: robot" if labelled else None, zorder=2 + i * 0.1)
        if tr.estimate and estimates:
            ax.plot(r.estimate[tr.run, :, 0], r.estimate[tr.run, :, 1], color=_darker(c), ls=":", lw=1.3,
                    label=f"{tr.label}: estimate" if labelled else None, zorder=3)
    for tr in traces:
        if tr.measurement:
            z = tr.result.measurement[tr.run]
            ax.plot(z[:, 0], z[:, 1], ".", color="0.45", ms=2.2, alpha=0.7, label="measurement z" if labelled else None,
                    zorder=1)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)


def _darker(hex_colour, by=0.55):
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))
    return "#" + "".join(f"{int(v * by):02x}" for v in (r, g, b))


def _velocities(ax_w, ax_v, traces, widths):
    first = traces[0].result
    t = first.time[:-1]
    ax_w.plot(t, first.w_d[:-1], "k--", lw=1.2, label="reference", zorder=4)
    ax_v.plot(t, first.v_d[:-1], "k--", lw=1.2, label="reference", zorder=4)
    for i, (tr, lw) in enumerate(zip(traces, widths)):
        r, c = tr.result, colour(tr.label, i)
        alpha = 0.55 if lw > 2 else 1.0
        for ax, u in ((ax_w, r.w), (ax_v, r.v)):
            ax.plot(r.time[:-1], u[tr.run], color=c, ls=tr.style, lw=lw * 0.85, alpha=alpha, label=f"{tr.label}: robot",
                    zorder=2 + i * 0.1)
    for ax, name, unit in ((ax_w, "angular velocity ω", "rad/s"), (ax_v, "linear velocity v", "m/s")):
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(alpha=0.3)


def experiment_figure(title, traces, equal_aspect=False, zoom=None, on_position=None):
    """The thesis's three panels: (a) position, (b) angular velocity, (c) linear velocity.

    The reference (P_d and the feed-forward ω_d, v_d of (2.57)-(2.58)) is drawn dashed in black; each
    trace's robot in its colour (the first widest, so that a trace drawn on it leaves it visible); with
    ``measurement`` the raw measurements z as grey dots and with ``estimate`` the filter's estimate
    dotted. With a ``zoom`` the figure has two rows: (a), a close-up of (a) (unlettered) and (d) each trace's distance
    to the reference; (b), (c) and (e) the estimation error |p̂ − p| beside the raw |z − p|.
    ``on_position(ax)`` draws more on panel (a) before the legend is made (a sensor's landmarks).
    """
    if zoom is None:
        fig = _figure(15, 5.2)
        ax_p, ax_w, ax_v = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.25, 1, 1]})
    else:
        fig = _figure(15, 9.0)
        axes = fig.subplot_mosaic([["p", "z", "d"], ["w", "v", "e"]])
        ax_p, ax_w, ax_v = axes["p"], axes["w"], axes["v"]
    fig.suptitle(title, fontsize=12)
    widths = _widths(traces)
    first = traces[0].result
    _positions(ax_p, traces, widths, estimates=zoom is None)
    ax_p.plot(*first.true_pose[traces[0].run, 0, :2], "ks", ms=6, mfc="none", label="robot start", zorder=5)
    _velocities(ax_w, ax_v, traces, widths)
    if on_position is not None:
        on_position(ax_p)
    if equal_aspect:
        ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_title("(a) position", fontsize=10)
    ax_w.set_title("(b) angular velocity", fontsize=10)
    ax_v.set_title("(c) linear velocity", fontsize=10)
    if zoom is None:
        _legend_below(fig, (ax_p, ax_w, ax_v))
        return fig
    _close_up(ax_p, axes["z"], traces, widths, zoom)
    _distances(axes["d"], axes["e"], traces, widths)
    _legend_below(fig, (ax_p, axes["z"], ax_w, axes["d"], axes["e"]), ncol=5)
    return fig


def _close_up(ax_p, ax_z, traces, widths, zoom):
    """The window of ``zoom`` around the last trace's robot and the reference at that time (widened to
    hold both, so the offset between them shows), drawn as its own panel and marked on (a)."""
    last = traces[-1]
    k = int(np.argmin(np.abs(last.result.time - zoom.t)))
    robot, ref = last.result.true_pose[last.run, k, :2], last.result.reference[k, :2]
    (cx, cy), (gx, gy) = (robot + ref) / 2, np.abs(robot - ref) / 2
    hx, hy = max(zoom.dx, gx + 0.3 * zoom.dx), max(zoom.dy, gy + 0.3 * zoom.dy)
    x0, x1, y0, y1 = cx - hx, cx + hx, cy - hy, cy + hy
    _positions(ax_z, traces, widths, labelled=True)
    ax_z.set_xlim(x0, x1)
    ax_z.set_ylim(y0, y1)
    ax_p.indicate_inset((x0, y0, x1 - x0, y1 - y0), edgecolor="0.2", lw=1.2, alpha=1.0)
    ax_z.set_title(f"close-up of (a): x {x0:.2f} to {x1:.2f} m, y {y0:.2f} to {y1:.2f} m "
                   f"(robot at t = {last.result.time[k]:g} s)", fontsize=10)


def _distances(ax_d, ax_e, traces, widths):
    """(d) |p − p_d| of each trace; (e) |p̂ − p| of each filtered trace and |z − p| of its measurements."""
    from ..analysis.metrics import position_error

    for i, (tr, lw) in enumerate(zip(traces, widths)):
        r, c = tr.result, colour(tr.label, i)
        ax_d.semilogy(r.time, position_error(r)[tr.run], color=c, ls=tr.style, lw=lw, alpha=0.55 if lw > 2 else 1.0,
                      label=f"{tr.label}: robot")
    for i, tr in enumerate(traces):
        r, c = tr.result, colour(tr.label, i)
        truth = r.true_pose[tr.run, :, :2]
        if tr.measurement:
            ax_e.plot(r.time, np.hypot(*(r.measurement[tr.run, :, :2] - truth).T), color="0.6", lw=0.7,
                      label=f"{tr.label}: |z − p| (measurement)" if sum(t.measurement for t in traces) > 1 else "|z − p| (measurement)")
    estimated = [(i, tr) for i, tr in enumerate(traces) if tr.estimate]
    for (i, tr), lw in zip(estimated, _widths(estimated)):
        r, c = tr.result, colour(tr.label, i)
        truth = r.true_pose[tr.run, :, :2]
        ax_e.plot(r.time, np.hypot(*(r.estimate[tr.run, :, :2] - truth).T), color=_darker(c), lw=lw * 0.9,
                  alpha=0.55 if lw > 2 else 1.0, label=f"{tr.label}: |p̂ − p| (estimate)")
    ax_d.set_title("(d) distance to the reference", fontsize=10)
    ax_d.set_ylabel("|p − p_d| (m)")
    ax_e.set_title("(e) position error of the estimate and of the measurement", fontsize=10)
    ax_e.set_ylabel("error against the true position (m)")
    ax_e.set_ylim(bottom=0)
    for ax in (ax_d, ax_e):
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3, which="both")


def tracking_error_figure(title, traces):
    """Fig. 4.14 as the thesis lays it out: (a) the linear velocity error v − v_d, (b) the angular velocity
    error ω − ω_d, linear axes; v_d and ω_d the feed-forward of (2.57)-(2.58)."""
    fig = _figure(13, 4.9)
    ax_v, ax_w = fig.subplots(1, 2)
    fig.suptitle(title, fontsize=12)
    for i, tr in enumerate(traces):
        r, c = tr.result, colour(tr.label, i)
        ax_v.plot(r.time[:-1], r.v[tr.run] - r.v_d[:-1], color=c, ls=tr.style, lw=1.3, label=tr.label)
        ax_w.plot(r.time[:-1], r.w[tr.run] - r.w_d[:-1], color=c, ls=tr.style, lw=1.3, label=tr.label)
    for ax, name, ylabel in ((ax_v, "(a) linear velocity error", "v − v_d (m/s)"),
                             (ax_w, "(b) angular velocity error", "ω − ω_d (rad/s)")):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    _legend_below(fig, (ax_v,))
    return fig


def sweep_figure(title, sweeps, fits, thesis_points):
    """Claim 1: peak speed against initial lateral error, the fitted lines, and Table 4.1's cells."""
    fig = _figure(8, 5.4)
    ax = fig.subplots()
    fig.suptitle(title, fontsize=12)
    for i, (label, (x, y)) in enumerate(sweeps.items()):
        c = colour(label, i)
        fit = fits[label]
        xs = np.array([min(x), max(x)])
        ax.plot(x, y, "o", color=c, ms=5, label=f"{label}: simulated")
        ax.plot(xs, fit["slope"] * xs + fit["intercept"], "-", color=c, lw=1.2,
                label=f"{label}: fit, slope {fit['slope']:.3f}, R² {fit['r2']:.3f}")
        if label in thesis_points:
            tx, ty = thesis_points[label]
            ax.plot(tx, ty, "x", color="k", ms=8, mew=1.8, label="thesis Table 4.1" if i == 0 else None)
    ax.set_xlabel("initial lateral error e_Y(0) (m)")
    ax.set_ylabel("peak linear speed (m/s)")
    ax.grid(alpha=0.3)
    _legend_below(fig, (ax,), ncol=2)
    return fig


def error_decay_figure(title, traces, position_error):
    """Claim 5: position error over a long run (log scale), one curve per trace."""
    fig = _figure(9, 5.4)
    ax = fig.subplots()
    fig.suptitle(title, fontsize=12)
    for i, tr in enumerate(traces):
        ax.semilogy(tr.result.time, position_error(tr.result)[tr.run], color=colour(tr.label, i), ls=tr.style, lw=1.3,
                    label=tr.label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error |p − p_d| (m)")
    ax.grid(alpha=0.3, which="both")
    _legend_below(fig, (ax,), ncol=2)
    return fig


def save(fig, folder, name):
    """Write ``name.png`` and ``name.svg`` into folder, without timestamps; returns the two file names."""
    import matplotlib

    files = (f"{name}.png", f"{name}.svg")
    with matplotlib.rc_context({"svg.hashsalt": "biotrack", "svg.fonttype": "path"}):
        fig.savefig(folder / files[0], metadata={"Software": None})
        fig.set_layout_engine("none")  # keep the layout just computed: the SVG gets the same one, faster
        fig.savefig(folder / files[1], metadata={"Date": None, "Creator": None})
    return files
