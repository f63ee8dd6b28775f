"""Every wait on another process is bounded, and says so when the bound is hit: a worker pool where no
call finishes, ffmpeg that takes no frame or never finishes its file."""

import multiprocessing
import os
import stat
import time

import pytest

from biotrack.runtime import interrupts, outputs


def test_a_pool_whose_workers_never_finish_is_ended_with_a_message():
    before = set(multiprocessing.active_children())
    start = time.monotonic()
    with pytest.raises(interrupts.WorkersStalled, match=r"no worker process finished its work within 2 s \(2 of 2 calls left\): the workers were ended"):
        interrupts.run_in_processes(time.sleep, [(600,), (600,)], 2, lambda index, future: None, stall=2.0)
    assert time.monotonic() - start < 60  # 2 s, and the spawn of the workers on a loaded machine
    assert set(multiprocessing.active_children()) - before == set()


def test_a_pool_that_finishes_leaves_no_worker():
    before = set(multiprocessing.active_children())
    done = []
    interrupts.run_in_processes(abs, [(-1,), (-2,), (-3,)], 2, lambda index, future: done.append((index, future.result())))
    assert sorted(done) == [(0, 1), (1, 2), (2, 3)]
    assert set(multiprocessing.active_children()) - before == set()


@pytest.fixture
def hung_ffmpeg(tmp_path, monkeypatch):
    """An ffmpeg that reads nothing and never ends (a stuck encoder), and a bound of 1 s."""
    from biotrack.report import run_figures

    script = tmp_path / "ffmpeg"
    script.write_text("#!/bin/sh\nexec sleep 600\n")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setattr(run_figures, "_ffmpeg", lambda: str(script))
    monkeypatch.setattr(run_figures, "FFMPEG_SECONDS", 1.0)
    return run_figures


def test_an_ffmpeg_that_takes_no_frame_is_stopped_and_nothing_is_left(tmp_path, hung_ffmpeg):
    import numpy as np

    out = tmp_path / "out"
    out.mkdir()
    sink = hung_ffmpeg._Mp4Sink(out / "x.mp4", 25, (640, 480))
    start = time.monotonic()
    with pytest.raises(OSError, match=r"ffmpeg took no frame for 1 s: it was stopped"):
        for _ in range(20):  # a frame is 1.2 MB: the pipe is full after the first
            sink.add(np.zeros((480, 640, 4), dtype=np.uint8))
    assert time.monotonic() - start < 30 and sink.process.poll() is not None


def test_an_ffmpeg_that_never_finishes_is_stopped(tmp_path, hung_ffmpeg):
    sink = hung_ffmpeg._Mp4Sink(tmp_path / "x.mp4", 25, (64, 48))
    with pytest.raises(OSError, match=r"ffmpeg did not finish the file within 1 s: it was stopped"):
        sink.close()
    assert sink.process.poll() is not None


def test_an_animation_whose_encoder_hangs_is_a_write_error_with_nothing_left(tmp_path, hung_ffmpeg):
    import biotrack

    result = biotrack.simulate(biotrack.load_scenario("line-4", {"T": 0.2}))
    with pytest.raises(outputs.WriteError, match=r"could not write '.*x.mp4': ffmpeg took no frame for 1 s: it was stopped; nothing was written"):
        hung_ffmpeg.animate_run(result, tmp_path / "x.mp4")
    assert os.listdir(tmp_path) == ["ffmpeg"]
