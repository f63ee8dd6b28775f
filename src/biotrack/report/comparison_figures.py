"""Figures of a comparison (``biotrack compare``), drawn with matplotlib's object API (no pyplot state).

``draw(comparison, out)`` writes ``<rank_by>.png`` (the suite's ranking metric per cell, mean and 95%
interval, a panel per scenario), ``ranks.png`` (the rank of every controller-filter pair per scenario)
and ``paths.png`` (run 0's path of each controller per path). Each controller has its colour of every
biotrack figure (``figures.colour``).
"""

import numpy as np
from matplotlib.ticker import MaxNLocator

from .figures import _figure, colour


def _controller_colours(suite):
    return {c.name: colour(c.name, i) for i, c in enumerate(suite.controllers)}


def _save(fig, path):
    fig.savefig(path, metadata={"Software": None})
    return path


def metric_figure(comparison):
    """The suite's ranking metric per cell: bars with the 95% interval of the mean, a panel per path and
    condition, one colour per controller. Intervals of a metric that cannot be negative stop at 0."""
    from ..analysis.metrics import UNITS

    c, s = comparison, comparison.suite
    df = c.summary()
    key = s.rank_by
    paths, conditions = [p.name for p in s.paths], [k.name for k in s.conditions]
    pairs = max(len(df[(df.path == p) & (df.condition == k)]) for p in paths for k in conditions)
    fig = _figure(4.4 * len(conditions) + 1.5, 0.22 * pairs * len(paths) + 1.2 * len(paths) + 1.0)
    axes = fig.subplots(len(paths), len(conditions), squeeze=False)
    colours = _controller_colours(s)
    for i, path in enumerate(paths):
        for j, condition in enumerate(conditions):
            ax = axes[i, j]
            part = df[(df.path == path) & (df.condition == condition)]
            y = np.arange(len(part))
            mean = part[key].to_numpy()
            lo, hi = part[f"{key}_ci_low"].to_numpy(), part[f"{key}_ci_high"].to_numpy()
            ax.barh(y, mean, color=[colours[n] for n in part.controller], height=0.75)
            if np.any(np.isfinite(lo)):  # one run has no interval
                ax.errorbar(mean, y, xerr=np.vstack([mean - lo, hi - mean]), fmt="none", ecolor="k", elinewidth=0.8, capsize=2)
            ax.set_yticks(y, [f"{r.controller} / {r['filter']}" for _, r in part.iterrows()], fontsize=7)
            ax.invert_yaxis()
            ax.set_title(f"{path}, {condition}", fontsize=9)
            ax.set_xlabel(f"{key} ({UNITS[key]})", fontsize=8)
            ax.tick_params(axis="x", labelsize=7)
            ax.xaxis.set_major_locator(MaxNLocator(4))  # a narrow panel's many ticks ran into each other
            ax.grid(alpha=0.3, axis="x")
    what = f"mean and 95% interval over {c.runs} runs" if c.runs > 1 else "one run, no interval"
    fig.suptitle(f"{s.name}: {key}, {what}", fontsize=11)
    return fig


def ranks_figure(comparison):
    """The rank (1 = best by the suite's rank_by) of every controller-filter pair in every scenario."""
    c, s = comparison, comparison.suite
    df = c.summary()
    pairs = [(k.name, f) for k in s.controllers for f in s.filters]
    scenarios = list(dict.fromkeys(cell.scenario_name for cell in c.cells))
    grid = np.full((len(pairs), len(scenarios)), np.nan)
    for _, row in df.iterrows():
        grid[pairs.index((row.controller, row["filter"])), scenarios.index(row.scenario)] = row["rank"]
    keep = ~np.all(np.isnan(grid), axis=1)
    grid, pairs = grid[keep], [p for p, k in zip(pairs, keep) if k]
    fig = _figure(0.55 * len(scenarios) + 4.5, 0.3 * len(pairs) + 2.4)
    ax = fig.subplots()
    im = ax.imshow(grid, cmap="viridis_r", aspect="auto")
    for (r, col), value in np.ndenumerate(grid):
        if np.isfinite(value):
            ax.text(col, r, f"{value:.0f}", ha="center", va="center", fontsize=7, color="w" if value > np.nanmax(grid) / 2 else "k")
    ax.set_xticks(range(len(scenarios)), scenarios, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(pairs)), [f"{a} / {b}" for a, b in pairs], fontsize=7)
    fig.colorbar(im, ax=ax, label=f"rank by {s.rank_by} (1 = best)", ticks=MaxNLocator(integer=True))
    ax.set_title(f"{s.name}: rank per scenario", fontsize=11)
    return fig


def paths_figure(comparison):
    """Run 0's path of each controller on each path of the suite, in its first condition (one filter per
    controller keeps a panel readable)."""
    c, s = comparison, comparison.suite
    paths, first = [p.name for p in s.paths], s.conditions[0].name
    colours = _controller_colours(s)
    fig = _figure(4.2 * len(paths), 4.8)
    axes = fig.subplots(1, len(paths), squeeze=False)[0]
    for ax, path in zip(axes, paths):
        shown = [cell for cell in zip(c.cells, c.first_pose, c.reference) if cell[0].path == path and cell[0].condition == first]
        one_filter = shown[0][0].filter
        ax.plot(shown[0][2][:, 0], shown[0][2][:, 1], "k--", lw=1.3, label="reference")
        for cell, pose, _ in shown:
            if cell.filter == one_filter:
                ax.plot(pose[:, 0], pose[:, 1], lw=1.1, color=colours[cell.controller], label=cell.controller)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{path}, {first}, filter {one_filter} (run 0)", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 7), frameon=False)
    return fig


def draw(comparison, out):
    """Write the three figures into folder ``out``; returns their paths."""
    key = comparison.suite.rank_by
    return [_save(metric_figure(comparison), out / f"{key}.png"), _save(ranks_figure(comparison), out / "ranks.png"),
            _save(paths_figure(comparison), out / "paths.png")]
