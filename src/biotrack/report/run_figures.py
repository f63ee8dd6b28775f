"""One run, seen: its three-panel figure (``plot_run``) and an animation of it (``animate_run``).

``SimResult.plot()`` and ``biotrack plot`` draw the report's figure of one run; ``biotrack animate``
(or ``biotrack run --animate``) writes the run as a GIF (through Pillow, which matplotlib brings) or an
MP4 (through ffmpeg: the one on the PATH, else the one the ``imageio-ffmpeg`` wheel carries, which the
extra ``biotrack[anim]`` installs). Drawn with matplotlib's object API, no pyplot state.
"""

import os
import time
from pathlib import Path

import numpy as np

from ..checks import check_number
from ..runtime.outputs import atomic_path
from .figures import Trace, _darker, _figure, colour, experiment_figure

CHI2_2DOF_95 = 5.991464547107979
"""The 95% quantile of chi-square with 2 degrees of freedom: the 95% ellipse of a position estimate."""


def _label(result):
    return result.scenario.get("controller", {}).get("type", "robot")


def _filter_type(result):
    return result.scenario.get("filter", {}).get("type", "none")


def _noisy(result):
    noise = result.scenario.get("noise", {})
    return any(np.any(np.asarray(noise.get(k, 0.0)) != 0) for k in ("Q", "R"))


def _check_run(result, run):
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or not 0 <= run < result.runs:
        raise ValueError(f"run must be an integer in [0, {result.runs - 1}] (the result has {result.runs} run(s)), got {run!r}")
    return int(run)


def plot_run(result, run=0, title=None):
    """The report's three panels for run ``run`` of a ``SimResult``: (a) position, (b) angular velocity,
    (c) linear velocity, against the reference; with noise, the measurements, and with a filter, its
    estimate. Returns a matplotlib Figure."""
    run = _check_run(result, run)
    filtered = _filter_type(result) != "none"
    measured = _noisy(result) and bool(np.isfinite(result.measurement[run]).any())  # a landmark sensor reads no pose
    trace = Trace(_label(result), result, measurement=measured, estimate=filtered, run=run)
    what = f"filter {_filter_type(result)}" if filtered else "no filter"
    sensor = result.scenario.get("sensor", {})
    if sensor.get("type", "pose") != "pose":
        what += f", {sensor['type']} sensor" + (f" at {sensor['rate']:g} Hz" if sensor.get("rate") else "")
    title = title or f"{result.name}: {_label(result)} controller, {what}, run {result.run_ids[run]} (seed {result.seed})"
    landmarks = sensor.get("landmarks") if result.readings is not None else None
    draw = (lambda ax: draw_landmarks(ax, result, run)) if landmarks else None
    return experiment_figure(title, [trace], equal_aspect=_closed_path(result), on_position=draw)


def draw_landmarks(ax, result, run, upto=None):
    """The map's landmarks on ``ax``: those run ``run`` saw filled, the others hollow, and a thin line of
    sight from the robot to each landmark it read, at every reading (up to step ``upto``)."""
    marks = np.asarray(result.scenario["sensor"]["landmarks"], dtype=float)
    readings = result.readings[run, : None if upto is None else upto + 1]  # (times, landmarks, 2)
    read = np.isfinite(readings[..., 0])
    seen = read.any(axis=0)
    steps, which = np.nonzero(read)
    if steps.size:
        robot = result.true_pose[run, steps, :2]
        segments = np.stack([robot, marks[which]], axis=1)
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segments, colors="tab:orange", linewidths=0.5, alpha=0.35, zorder=1,
                                         label=f"readings ({steps.size})"))
    ax.plot(*marks[seen].T, "^", color="tab:orange", mec="k", ms=9, ls="none", zorder=6, label=f"landmark seen ({seen.sum()})")
    if (~seen).any():
        ax.plot(*marks[~seen].T, "^", color="none", mec="k", ms=9, ls="none", zorder=6, label=f"landmark not seen ({(~seen).sum()})")


def _closed_path(result):
    """True when the reference's extent is about as tall as it is wide (a circle, an ellipse, an eight),
    where an equal aspect shows the path as it is; a line keeps free axes."""
    span = np.ptp(result.reference[:, :2], axis=0)
    return bool(span.min() > 0.2 * span.max())


FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
ANIMATION_SUFFIXES = (".gif", ".mp4")


def check_figure_path(path, option="--out"):
    """Refuse (ValueError naming ``option``) a figure file of a kind not written; returns it as a Path."""
    path = Path(path)
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"{option}: a figure is written as .png, .svg or .pdf, got {path.name!r}")
    return path


def check_animation_path(path, option="--out"):
    """Refuse (ValueError naming ``option``) an animation file of a kind not written, or an .mp4 without
    ffmpeg, before any frame is drawn; returns it as a Path."""
    path = Path(path)
    if path.suffix.lower() not in ANIMATION_SUFFIXES:
        raise ValueError(f"{option}: an animation is written as .gif or .mp4, got {path.name!r}")
    if path.suffix.lower() == ".mp4":
        _ffmpeg()
    return path


def save_figure(fig, path):
    """Write a figure to ``path`` (.png, .svg or .pdf), whole or not at all."""
    path = check_figure_path(path)
    with atomic_path(path) as part:
        fig.savefig(part, format=path.suffix[1:].lower(), metadata={"Software": None} if path.suffix.lower() == ".png" else None)
    return path


# ---- the animation --------------------------------------------------------------------------------


def _footprint(pose, wheel_radius, track_width):
    """Outlines of the robot at ``pose``: its body (a disc of the track's width) and its two wheels
    (2R long, R/2 wide) on the axle, at the scenario's geometry, and the heading tick."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    rot = np.array([[c, -s], [s, c]])
    a = np.linspace(0, 2 * np.pi, 40)
    body = 0.5 * track_width * np.column_stack([np.cos(a), np.sin(a)])
    L, W = wheel_radius, 0.25 * wheel_radius
    wheel = np.array([[-L, -W], [L, -W], [L, W], [-L, W], [-L, -W]])
    half = 0.5 * track_width
    left, right = wheel + [0.0, half], wheel + [0.0, -half]
    tick = np.array([[0.0, 0.0], [0.5 * track_width, 0.0]])
    return [p @ rot.T + [x, y] for p in (body, left, right, tick)]


def _ellipse(mean, cov, k=CHI2_2DOF_95, n=60):
    """The points of {p : (p − mean)ᵀ cov⁻¹ (p − mean) = k}: the 95% ellipse of a 2-D estimate."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    radii = np.sqrt(np.clip(vals, 0.0, None) * k)
    a = np.linspace(0, 2 * np.pi, n)
    return mean + (vecs @ (radii[:, None] * np.vstack([np.cos(a), np.sin(a)]))).T


def _ffmpeg():
    """The ffmpeg to encode an MP4 with: the one on the PATH, else the one of the imageio-ffmpeg wheel."""
    import shutil

    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ValueError("an .mp4 needs ffmpeg: install it, or pip install 'biotrack[anim]' (the imageio-ffmpeg wheel "
                         "carries one); or write a .gif") from None
    return imageio_ffmpeg.get_ffmpeg_exe()


class _GifSink:
    """Frames into a GIF through Pillow (each frame reduced to a palette of its own, as it comes)."""

    def __init__(self, path, fps, size):
        self.path, self.duration, self.frames = path, 1000.0 / fps, []

    def add(self, rgba):
        from PIL import Image

        self.frames.append(Image.fromarray(rgba[..., :3]).quantize(colors=64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))

    def abort(self):
        self.frames = []

    def close(self):
        first, *rest = self.frames
        first.save(self.path, format="GIF", save_all=True, append_images=rest, duration=self.duration, loop=0, optimize=False, disposal=1)


FFMPEG_SECONDS = 300.0
"""The longest an MP4's ffmpeg may take to accept a frame or to finish the file before it is stopped."""


class _Mp4Sink:
    """Frames into an H.264 MP4 through an ffmpeg process fed raw RGBA on its standard input."""

    def __init__(self, path, fps, size):
        import subprocess

        width, height = size
        self.process = subprocess.Popen(
            [_ffmpeg(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{width}x{height}",
             "-r", str(fps), "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
             "-f", "mp4", str(path)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def add(self, rgba):
        """Write a frame to ffmpeg, waiting at most ``FFMPEG_SECONDS`` for it to take it."""
        import select

        fd, data, deadline = self.process.stdin.fileno(), memoryview(rgba.tobytes()), time.monotonic() + FFMPEG_SECONDS
        os.set_blocking(fd, False)
        while data:
            if not select.select([], [fd], [], max(0.0, deadline - time.monotonic()))[1]:
                self._stop(f"ffmpeg took no frame for {FFMPEG_SECONDS:g} s")
            try:
                data = data[os.write(fd, data):]
            except BlockingIOError:
                continue

    def abort(self):
        """End ffmpeg at once (the file is not wanted)."""
        if self.process.poll() is None:
            self.process.kill()
        self.process.communicate()

    def _stop(self, why):
        self.abort()
        raise OSError(f"{why}: it was stopped")

    def close(self):
        import subprocess

        try:
            _, err = self.process.communicate(timeout=FFMPEG_SECONDS)
        except subprocess.TimeoutExpired:
            self._stop(f"ffmpeg did not finish the file within {FFMPEG_SECONDS:g} s")
        if self.process.returncode:  # an OSError: a full disk is the usual cause
            raise OSError(f"ffmpeg failed: {err.decode(errors='replace').strip()}")


_SINKS = {".gif": _GifSink, ".mp4": _Mp4Sink}


def _show_belief(scene, estimate, covariance, measurements):
    """Move a scene's ``measurements``, ``estimate`` and ``ellipse`` lines (each None where not drawn) to the
    measurements (m, >= 2), the estimate (x, y, ...) and its 95% ellipse of position covariance (2, 2)."""
    if scene.measurements is not None and measurements is not None:
        scene.measurements.set_data(measurements[:, 0], measurements[:, 1])
    if scene.estimate is not None and estimate is not None:
        scene.estimate.set_data([estimate[0]], [estimate[1]])
        if covariance is not None and np.all(np.isfinite(covariance)):
            ring = _ellipse(np.asarray(estimate[:2]), covariance)
            scene.ellipse.set_data(ring[:, 0], ring[:, 1])


class RobotOnMap:
    """The animation's drawing of one robot on the map ``ax``: the reference path and the point P_d(t) on
    it, the robot's trail and its footprint (body and wheels at the scenario's geometry), the latest
    measurements and the filter's estimate with its 95% ellipse. ``update`` moves them to an instant;
    ``artists`` are the ones that move (for blitting)."""

    def __init__(self, ax, reference, colour, wheel_radius, track_width, estimate=True, measurements=False):
        self.wheel_radius, self.track_width = wheel_radius, track_width
        ax.plot(reference[:, 0], reference[:, 1], "k--", lw=0.8, alpha=0.5, label="reference path")
        self.trail, = ax.plot([], [], color=colour, lw=1.4, label="robot's trail")
        self.target, = ax.plot([], [], "o", color="k", ms=6, mfc="none", mew=1.5, label="reference P_d(t)")
        self.measurements = ax.plot([], [], ".", color="0.55", ms=2, alpha=0.6, zorder=1, label="measurements (last 1 s)")[0] if measurements else None
        self.estimate = ax.plot([], [], "+", color=_darker(colour), ms=9, mew=1.6, label="estimate")[0] if estimate else None
        self.ellipse = ax.plot([], [], color=_darker(colour), lw=1.0, label="95% ellipse of the estimate")[0] if estimate else None
        self.parts = [ax.plot([], [], color=colour, lw=lw)[0] for lw in (1.5, 3.0, 3.0, 1.5)]
        self.parts[0].set_label(f"robot (track {track_width:g} m, wheel radius {wheel_radius:g} m)")
        # drawn in this order (blitting draws what moves in list order): the measurements under the trail
        self.artists = [a for a in (self.measurements,) if a is not None] + [self.trail, self.target, *self.parts] + [
            a for a in (self.estimate, self.ellipse) if a is not None]

    def update(self, trail, pose, target, estimate=None, covariance=None, measurements=None):
        """The robot at ``pose`` (x, y, theta) after its ``trail`` (positions so far, (k, >= 2)), the
        reference point ``target`` (x, y, ...), the estimate (x, y, ...) with its position covariance
        (2, 2), the measurements (m, >= 2)."""
        self.trail.set_data(trail[:, 0], trail[:, 1])
        self.target.set_data([target[0]], [target[1]])
        for line, outline in zip(self.parts, _footprint(pose, self.wheel_radius, self.track_width)):
            line.set_data(outline[:, 0], outline[:, 1])
        _show_belief(self, estimate, covariance, measurements)


class CloseUp:
    """An inset of the map ``ax`` that follows the robot, ``2 * half`` metres wide: the true position, its
    last second of trail, the measurements, and the estimate with its 95% ellipse, which are millimetres
    to centimetres across and vanish inside the to-scale robot of the map. Its limits move with the robot,
    so it has no ticks: its title says its width."""

    CORNERS = ((0.64, 0.56), (0.64, 0.04), (0.02, 0.04), (0.02, 0.56))
    SIZE = 0.34

    def __init__(self, ax, colour, half, path, estimate=True, measurements=False):
        """``path``: the points (x, y) the map shows moving (the reference, the robot's path); the inset
        takes the corner of the map that covers the fewest of them."""
        self.half = half
        ax.figure.draw_without_rendering()  # the map's final limits
        at = ax.transAxes.inverted().transform(ax.transData.transform(np.asarray(path)[:, :2]))
        covered = [np.sum(np.all((at >= c) & (at <= np.add(c, self.SIZE)), axis=1)) for c in self.CORNERS]
        self.ax = ax.inset_axes([*self.CORNERS[int(np.argmin(covered))], self.SIZE, self.SIZE])
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        self.ax.set_aspect("equal", adjustable="box")
        self.ax.set_title(f"close-up on the robot, {_width(2 * half)} wide", fontsize=7, pad=2)
        dark = _darker(colour)
        self.measurements = self.ax.plot([], [], ".", color="0.55", ms=3, alpha=0.7)[0] if measurements else None
        self.trail, = self.ax.plot([], [], color=colour, lw=1.4)
        self.robot, = self.ax.plot([], [], "o", color=colour, ms=4)
        self.estimate = self.ax.plot([], [], "+", color=dark, ms=10, mew=1.6)[0] if estimate else None
        self.ellipse = self.ax.plot([], [], color=dark, lw=1.0)[0] if estimate else None
        self.artists = [a for a in (self.measurements, self.trail, self.robot, self.estimate, self.ellipse) if a is not None]

    def update(self, trail, pose, estimate=None, covariance=None, measurements=None):
        x, y = pose[0], pose[1]
        self.ax.set_xlim(x - self.half, x + self.half)
        self.ax.set_ylim(y - self.half, y + self.half)
        self.trail.set_data(trail[:, 0], trail[:, 1])
        self.robot.set_data([x], [y])
        _show_belief(self, estimate, covariance, measurements)


def close_up_half_width(pose, estimate=None, covariance=None, measurement=None):
    """The half width (m) of a close-up that holds the run's typical estimate error, 95% ellipse and
    measurement spread: three times the largest of their medians over the run (the steps where they are
    finite: a run that stopped is NaN after), at least 5 mm."""
    spreads = [np.array([0.005 / 3])]
    if estimate is not None:
        spreads.append(np.hypot(*(estimate[:, :2] - pose[:, :2]).T))
    if covariance is not None:
        finite = covariance[np.all(np.isfinite(covariance[:, :2, :2]), axis=(1, 2)), :2, :2]
        spreads.append(np.sqrt(CHI2_2DOF_95 * np.linalg.eigvalsh(finite)[:, -1]) if len(finite) else np.array([]))
    if measurement is not None:
        spreads.append(np.hypot(*(measurement[:, :2] - pose[: len(measurement), :2]).T))
    return 3 * max(float(np.median(s[np.isfinite(s)])) for s in spreads if np.isfinite(s).any())


def _width(metres):
    return f"{metres * 100:.3g} cm" if metres < 1 else f"{metres:.3g} m"


def check_animation_options(fps, speed):
    """Refuse an ``fps`` or ``speed`` an animation cannot take (ValueError naming it)."""
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or not 1 <= fps <= 120:
        raise ValueError(f"fps must be an integer in [1, 120], got {fps!r}")
    check_number("speed", speed, above=0)


def write_frames(fig, moving, draw, frames, path, fps):
    """Write the animation of ``fig`` to ``path`` (.gif or .mp4, whole or not at all): a frame for each of
    ``frames``, drawn by ``draw(frame)``, which moves the artists ``moving``. Blitting: the axes, ticks and
    legends are drawn once; each frame redraws only what moves."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    for artist in moving:
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    size = canvas.get_width_height()
    with atomic_path(path) as part:
        sink = _SINKS[path.suffix.lower()](part, fps, size)
        try:
            for frame in frames:
                draw(frame)
                canvas.restore_region(background)
                for artist in moving:
                    fig.draw_artist(artist)
                sink.add(np.asarray(canvas.buffer_rgba()))
        except BaseException:
            sink.abort()
            raise
        sink.close()
    return path


def animate_run(result, path, run=0, fps=25, speed=1.0, dpi=90):
    """Write run ``run`` of a ``SimResult`` as an animation (``.gif`` or ``.mp4``) at ``fps`` frames per
    second of ``speed`` times real time: the robot's footprint with its wheels at the scenario's geometry,
    the reference moving ahead, the trail, the measurements, the estimate with its 95% ellipse, and the
    commands v and ω as they are issued. Returns the path; the file is written whole or not at all."""
    run = _check_run(result, run)
    path = check_animation_path(path)  # a missing encoder is said before any frame is drawn
    check_animation_options(fps, speed)
    robot = result.scenario.get("robot", {})
    R, D = float(robot.get("wheel_radius", 0.05)), float(robot.get("track_width", 0.3))
    filtered = _filter_type(result) != "none"
    noisy = _noisy(result) and bool(np.isfinite(result.measurement[run]).any())  # a landmark sensor reads no pose
    c = colour(_label(result))
    t, ref = result.time, result.reference
    pose, z, est, P = result.true_pose[run], result.measurement[run], result.estimate[run], result.covariance[run]
    v, w = result.v[run], result.w[run]
    frames = np.unique(np.round(np.arange(0.0, t[-1] + 1e-9, speed / fps) / result.dt).astype(int).clip(0, t.size - 1))

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = _figure(11, 5.2)
    fig.set_dpi(dpi)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.5, 1])
    ax = fig.add_subplot(grid[:, 0])
    ax_v, ax_w = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    what = f"filter {_filter_type(result)}" if filtered else "no filter"
    fig.suptitle(f"{result.name}: {_label(result)} controller, {what}, run {result.run_ids[run]}", fontsize=11)
    scene = RobotOnMap(ax, ref, c, R, D, estimate=filtered, measurements=noisy)
    lo = np.minimum(ref[:, :2].min(axis=0), pose[:, :2].min(axis=0)) - 2 * D
    hi = np.maximum(ref[:, :2].max(axis=0), pose[:, :2].max(axis=0)) + 2 * D
    ax.update_datalim([lo, hi])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    sight, last_sample = None, None
    if result.readings is not None and result.scenario.get("sensor", {}).get("landmarks"):
        from matplotlib.collections import LineCollection

        marks = np.asarray(result.scenario["sensor"]["landmarks"], dtype=float)
        read = np.isfinite(result.readings[run, :, :, 0])  # (times, landmarks)
        last_sample = np.maximum.accumulate(np.where(read.any(axis=1), np.arange(t.size), -1))
        ax.plot(*marks.T, "^", color="tab:orange", mec="k", ms=8, ls="none", label="landmarks")
        sight = ax.add_collection(LineCollection([], colors="tab:orange", linewidths=0.9, label="the last reading's lines of sight"))
    close = None
    if filtered or noisy:
        half = close_up_half_width(pose, est if filtered else None, P if filtered else None, z if noisy else None)
        if half < D:  # what it shows would be lost inside the robot's footprint on the map
            close = CloseUp(ax, c, half, np.vstack([ref[:, :2], pose[:, :2]]), estimate=filtered, measurements=noisy)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=10)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize=7, frameon=False)

    strips = []
    for axis, u, ud, name in ((ax_v, v, result.v_d, "v (m/s)"), (ax_w, w, result.w_d, "ω (rad/s)")):
        axis.plot(t[:-1], ud[:-1], "k--", lw=0.9, label="feed-forward")
        axis.set_xlim(0, t[-1])
        span = np.concatenate([u, ud])
        pad = 0.05 * (np.ptp(span) or 1.0)
        axis.set_ylim(span.min() - pad, span.max() + pad)
        axis.set_ylabel(name)
        axis.grid(alpha=0.3)
        strips.append(axis.plot([], [], color=c, lw=1.2, label="command")[0])
    ax_w.set_xlabel("t (s)")
    ax_v.legend(loc="upper right", fontsize=7)
    cursor = [axis.axvline(0, color="0.4", lw=0.8) for axis in (ax_v, ax_w)]

    def draw(k):
        recent = z[max(0, k - int(round(1.0 / result.dt))): k + 1] if noisy else None
        scene.update(pose[: k + 1], pose[k], ref[k], est[k] if filtered else None, P[k, :2, :2] if filtered else None, recent)
        if close is not None:
            close.update(pose[max(0, k - int(round(1.0 / result.dt))): k + 1], pose[k], est[k] if filtered else None,
                         P[k, :2, :2] if filtered else None, recent)
        if sight is not None:
            j = last_sample[k]
            sight.set_segments([[pose[k, :2], marks[i]] for i in np.flatnonzero(read[j])] if j >= 0 else [])
        n = min(k, v.size)
        for line, u in zip(strips, (v, w)):
            line.set_data(t[:n], u[:n])
        for line in cursor:
            line.set_xdata([t[k], t[k]])
        clock.set_text(f"t = {t[k]:5.2f} s")

    moving = [*scene.artists, *strips, *cursor, clock] + ([sight] if sight is not None else []) + (close.artists if close else [])
    write_frames(fig, moving, draw, frames, path, fps)
    return path
