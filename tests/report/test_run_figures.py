"""One run, seen: SimResult.plot(), the animation's geometry and files (GIF through Pillow, MP4 through ffmpeg)."""

import warnings

import numpy as np
import pytest

import biotrack
from biotrack.report import run_figures
from conftest import require


@pytest.fixture(scope="module")
def noisy():
    return biotrack.simulate(biotrack.load_scenario("circle-noise", {"T": 3.0}), runs=2, seed=3)


def test_plot_draws_the_reports_three_panels_of_the_chosen_run(noisy, tmp_path):
    fig = noisy.plot(run=1, path=tmp_path / "run.png")
    ax_p, ax_w, ax_v = fig.axes
    assert [a.get_title() for a in fig.axes] == ["(a) position", "(b) angular velocity", "(c) linear velocity"]
    labels = [line.get_label() for line in ax_p.get_lines()]
    assert labels == ["reference", "bioinspired: robot", "bioinspired: estimate", "measurement z", "robot start"]
    robot, estimate = ax_p.get_lines()[1:3]
    assert np.array_equal(robot.get_xdata(), noisy.true_pose[1, :, 0])
    assert np.array_equal(estimate.get_ydata(), noisy.estimate[1, :, 1])
    assert np.array_equal(ax_v.get_lines()[1].get_ydata(), noisy.v[1])
    assert (tmp_path / "run.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match=r"run must be an integer in \[0, 1\]"):
        noisy.plot(run=2)
    with pytest.raises(ValueError, match=r"written as .png, .svg or .pdf"):
        noisy.plot(path=tmp_path / "run.bmp")
    assert not (tmp_path / "run.bmp").exists()


def test_the_footprint_has_its_wheels_on_the_axle_at_the_scenarios_geometry():
    R, D = 0.05, 0.3
    body, left, right, tick = run_figures._footprint((1.0, 2.0, np.pi / 2), R, D)
    assert np.allclose(np.hypot(body[:, 0] - 1.0, body[:, 1] - 2.0), D / 2)  # a disc of the track's width
    assert np.allclose(left[:-1].mean(axis=0), [1.0 - D / 2, 2.0])  # heading +y: the left wheel at -x
    assert np.allclose(right[:-1].mean(axis=0), [1.0 + D / 2, 2.0])
    assert np.isclose(np.ptp(left[:, 1]), 2 * R)  # a wheel is 2R long along the heading
    assert np.allclose(tick[-1], [1.0, 2.0 + D / 2])


def test_the_ellipse_is_the_95_percent_contour_of_the_estimate():
    from scipy import stats

    cov = np.array([[4e-4, 1e-4], [1e-4, 1e-4]])
    ring = run_figures._ellipse(np.array([1.0, -1.0]), cov)
    d = ring - [1.0, -1.0]
    quad = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    assert np.allclose(quad, stats.chi2.ppf(0.95, 2))


def test_a_gif_has_a_frame_per_step_of_1_over_fps_and_is_written_whole(noisy, tmp_path):
    from PIL import Image

    short = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 2.0}), runs=1, seed=1)
    path = run_figures.animate_run(short, tmp_path / "line.gif", fps=5)
    with Image.open(path) as gif:
        assert gif.n_frames == int(round(short.time[-1] * 5)) + 1
        gif.seek(gif.n_frames - 1)
        assert np.asarray(gif.convert("RGB")).std() > 10  # a drawn frame, not a blank one
    assert [p.name for p in tmp_path.iterdir()] == ["line.gif"]  # no part file left
    with pytest.raises(ValueError, match="fps must be an integer"):
        run_figures.animate_run(short, tmp_path / "x.gif", fps=0)


def test_the_close_up_follows_the_robot_where_the_map_is_empty_and_holds_its_estimate(noisy):
    """The estimate and its 95% ellipse are millimetres across, inside the 0.3 m robot on the map: an inset
    follows the robot at a width that holds the run's errors, in the corner the paths leave free."""
    from biotrack.report.figures import _figure

    run = 0
    pose, est, P, z = noisy.true_pose[run], noisy.estimate[run], noisy.covariance[run], noisy.measurement[run]
    half = run_figures.close_up_half_width(pose, est, P, z)
    error = np.hypot(*(est[:, :2] - pose[:, :2]).T)
    assert np.median(error) < half / 3 and np.mean(error < half) > 0.95
    assert half < 0.3  # smaller than the robot it would vanish in
    stopped = [a.copy() for a in (est, P, z)]
    for a in stopped:
        a[len(a) // 2:] = np.nan  # a run that stopped halfway: NaN after
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert 0.005 <= run_figures.close_up_half_width(pose, *stopped) < 0.3
    fig = _figure(6, 4)
    ax = fig.subplots()
    line = np.column_stack([np.linspace(0, 10, 50), np.full(50, 3.0)])  # a line across the top half of the map
    ax.plot(*line.T)
    ax.update_datalim([[0, 0], [10, 4.2]])
    close = run_figures.CloseUp(ax, "#1f77b4", half, line, measurements=True)
    assert close.ax.get_position().y0 < ax.get_position().y0 + 0.1 * ax.get_position().height  # a bottom corner
    close.update(pose[:10], pose[9], est[9], P[9, :2, :2], z[:10])
    assert np.allclose(np.mean(close.ax.get_xlim()), pose[9, 0]) and np.allclose(np.diff(close.ax.get_ylim()), 2 * half)


def test_an_mp4_through_the_ffmpeg_of_the_anim_extra(noisy, tmp_path):
    imageio_ffmpeg = require("imageio_ffmpeg")
    path = noisy.animate(tmp_path / "circle.mp4", run=1, fps=10)
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames == int(round(noisy.time[-1] * 10)) + 1 and seconds == pytest.approx(frames / 10, abs=0.15)


def test_without_ffmpeg_an_mp4_is_refused_with_what_to_install(noisy, tmp_path, monkeypatch):
    import shutil
    import sys

    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if the anim extra were not installed
    with pytest.raises(ValueError, match=r"pip install 'biotrack\[anim\]'"):
        noisy.animate(tmp_path / "x.mp4")
    assert not any(tmp_path.iterdir())


def test_a_landmark_runs_figure_draws_the_map_and_what_was_read():
    r = biotrack.simulate(biotrack.load_scenario("line-landmarks", {"T": 3.0}), runs=1)
    fig = r.plot()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    seen = int(np.isfinite(r.readings[0, :, :, 0]).any(axis=0).sum())
    assert f"landmark seen ({seen})" in labels and f"landmark not seen ({5 - seen})" in labels
    assert f"readings ({int(np.isfinite(r.readings[0, :, :, 0]).sum())})" in labels
    assert "measurement z" not in labels  # a landmark sensor reads no pose
