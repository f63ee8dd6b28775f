"""Figures of the reproduction report, drawn with matplotlib's object API (no pyplot, no global state).

matplotlib is imported inside the functions, so importing ``biotrack.report`` does not pull it in.
Every figure keeps its legend outside the axes (below them), so no legend covers data. Files are
written without timestamps (PNG and SVG), so a rerun gives the same figures.
"""

from dataclasses import dataclass

import numpy as np

COLOURS = {
    "backstepping": "#d62728",
    "bioinspired": "#1f77b4",
    "without filter": "#ff7f0e",
    "with UKF": "#2ca02c",
}
_EXTRA = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


def colour(label, index=0):
    return COLOURS.get(label, _EXTRA[index % len(_EXTRA)])


@dataclass(frozen=True)
class Trace:
    """One simulation drawn in a figure: its legend label, its result (run 0 is drawn), what to show."""

    label: str
    result: object
    measurement: bool = False
    estimate: bool = False


@dataclass(frozen=True)
class Zoom:
    """An inset of the position panel: a window (half-widths dx, dy in m) around the last trace's robot at
    time t, drawn at ``rect`` (x0, y0, width, height in axes fractions) where the paths leave the panel
    empty; ``room`` widens the panel on the right by that fraction of the paths' width to make such
    room (beside a circle)."""

    t: float
    dx: float
    dy: float
    rect: tuple
    room: float = 0.0


def _figure(width, height):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained", dpi=110)


def _legend_below(fig, axes, ncol=4):
    """One legend for the whole figure, outside and below the panels (it never covers a curve)."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(ncol, len(labels)), frameon=False)


def experiment_figure(title, traces, equal_aspect=False, zoom=None):
    """The thesis's three panels: (a) position, (b) angular velocity, (c) linear velocity.

    The reference (P_d and the feed-forward w_d, v_d of (2.57)-(2.58)) is drawn dashed in black; each
    trace's robot in its colour; with ``measurement`` the raw measurements z as grey dots and with
    ``estimate`` the UKF's estimate dotted.
    """
    fig = _figure(15, 5.2)
    ax_p, ax_w, ax_v = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.25, 1, 1]})
    fig.suptitle(title, fontsize=12)
    first = traces[0].result
    ax_p.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1.3, label="reference")
    ax_p.plot(*first.true_pose[0, 0, :2], "ks", ms=6, mfc="none", label="robot start")
    t = first.time[:-1]
    ax_w.plot(t, first.w_d[:-1], "k--", lw=1.3, label="reference")
    ax_v.plot(t, first.v_d[:-1], "k--", lw=1.3, label="reference")
    insets = [ax_p.inset_axes(zoom.rect)] if zoom else []
    for i, tr in enumerate(traces):
        r, c = tr.result, colour(tr.label, i)
        for ax in (ax_p, *insets):
            if tr.measurement:
                ax.plot(r.measurement[0, :, 0], r.measurement[0, :, 1], ".", color="0.55", ms=2.0,
                        label="measurement z")
            ax.plot(r.true_pose[0, :, 0], r.true_pose[0, :, 1], color=c, lw=1.6, label=f"{tr.label}: robot")
            if tr.estimate:
                ax.plot(r.estimate[0, :, 0], r.estimate[0, :, 1], color="k", ls=":", lw=1.2, label="UKF estimate")
        alpha = 0.75 if len(traces) > 1 and i == 0 else 1.0
        ax_w.plot(t, r.w[0], color=c, lw=1.2, alpha=alpha, label=f"{tr.label}: robot")
        ax_v.plot(t, r.v[0], color=c, lw=1.2, alpha=alpha, label=f"{tr.label}: robot")
    for ax, name, unit in ((ax_w, "angular velocity ω", "rad/s"), (ax_v, "linear velocity v", "m/s")):
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(alpha=0.3)
    ax_p.set_xlabel("x (m)")
    ax_p.set_ylabel("y (m)")
    ax_p.grid(alpha=0.3)
    if zoom and zoom.room:  # widen the data limits, so the equal aspect can still choose the limits
        (x0, y0), (x1, _) = ax_p.dataLim.get_points()
        ax_p.update_datalim([(x1 + zoom.room * (x1 - x0), y0)])
        ax_p.autoscale_view()
    if equal_aspect:
        ax_p.set_aspect("equal", adjustable="datalim")
    if zoom:
        k = int(np.argmin(np.abs(first.time - zoom.t)))
        cx, cy = traces[-1].result.true_pose[0, k, :2]
        inset = insets[0]
        inset.set_xlim(cx - zoom.dx, cx + zoom.dx)
        inset.set_ylim(cy - zoom.dy, cy + zoom.dy)
        inset.tick_params(labelsize=7)
        inset.set_title(f"zoom near t = {zoom.t:g} s", fontsize=8)
        ax_p.indicate_inset_zoom(inset, edgecolor="0.3")
    ax_p.set_title("(a) position", fontsize=10)
    ax_w.set_title("(b) angular velocity", fontsize=10)
    ax_v.set_title("(c) linear velocity", fontsize=10)
    _legend_below(fig, (ax_p, ax_w, ax_v))
    return fig


def tracking_error_figure(title, traces, position_error):
    """Fig. 4.14 in the thesis's three-panel form: (a) position error |p - p_d| (log scale), (b) ω − ω_d,
    (c) v − v_d (symmetric-log scale, so both the start and the steady-state ripple show)."""
    fig = _figure(15, 4.9)
    ax_p, ax_w, ax_v = fig.subplots(1, 3)
    fig.suptitle(title, fontsize=12)
    for i, tr in enumerate(traces):
        r, c = tr.result, colour(tr.label, i)
        ax_p.semilogy(r.time, position_error(r)[0], color=c, lw=1.4, label=tr.label)
        ax_w.plot(r.time[:-1], r.w[0] - r.w_d[:-1], color=c, lw=1.2, label=tr.label)
        ax_v.plot(r.time[:-1], r.v[0] - r.v_d[:-1], color=c, lw=1.2, label=tr.label)
    for ax in (ax_w, ax_v):
        ax.set_yscale("symlog", linthresh=1e-2)
    labels = (("(a) position error", "|p − p_d| (m)"), ("(b) angular velocity error", "ω − ω_d (rad/s)"),
              ("(c) linear velocity error", "v − v_d (m/s)"))
    for ax, (name, ylabel) in zip((ax_p, ax_w, ax_v), labels):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    _legend_below(fig, (ax_p,))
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
        ax.semilogy(tr.result.time, position_error(tr.result)[0], color=colour(tr.label, i), lw=1.3, label=tr.label)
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
