"""Helpers every figure uses."""

import numpy as np

from biotrack.report.figures import _figure, label_points


def _boxes(fig, texts):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)  # an annotation finds its place as it is drawn
    return [Text.get_window_extent(t, renderer) for t in texts]  # the text's own box, not its line


def test_labels_of_clustered_points_cover_neither_each_other_nor_the_points():
    """A Pareto front's points bunch up (the sweep's circle: seven labels on one spot); each label finds a
    free place, and a label moved off its point is tied to it by a line."""
    rng = np.random.default_rng(3)
    front = np.column_stack([1.0 + 0.01 * np.arange(12), 0.012 + 0.0005 * rng.random(12)])
    others = np.column_stack([rng.uniform(1, 2.2, 40), rng.uniform(0.01, 0.8, 40)])
    fig = _figure(5, 4)
    ax = fig.subplots()
    ax.scatter(*others.T, s=10)
    ax.plot(*front.T, "o-")
    ax.set_yscale("log")
    label_points(ax, front, [str(60 + i) for i in range(12)], avoid=others)
    boxes = _boxes(fig, ax.texts)
    assert len(boxes) == 12
    for i, a in enumerate(boxes):
        assert not any(a.overlaps(b) for b in boxes[i + 1:]), i
        for x, y in ax.transData.transform(np.vstack([front, others])):
            assert not (a.x0 < x < a.x1 and a.y0 < y < a.y1), (i, x, y)
    assert any(t.arrow_patch is not None for t in ax.texts)  # the bunched ones stand off, tied to their points
