"""The time left that every bar of biotrack shows (``progress.remaining_column``): the pace of all the work
done, the time spent compiling left out, "compiling" while kernels compile."""

from rich.progress import Progress

from biotrack import _jit
from biotrack.runtime.progress import remaining_column


def _bar(clock):
    column = remaining_column()
    bar = Progress(column, get_time=lambda: clock[0], auto_refresh=False, disable=True)
    return bar, bar.add_task("work", total=100), column


def _left(bar, task, column):
    return column.render(bar.tasks[task]).plain


def test_the_time_left_is_the_work_left_at_the_pace_of_the_work_done(monkeypatch):
    monkeypatch.setattr(_jit.compile_notice, "depth", 0)
    clock = [0.0]
    bar, task, column = _bar(clock)
    bar.start_task(task)
    assert _left(bar, task, column) == "-:--:--"  # nothing done yet: no pace
    clock[0] = 10.0
    bar.update(task, completed=25)
    assert _left(bar, task, column) == "0:00:30"
    clock[0] = 70.0  # the next cell takes long: the pace falls and the time left grows (it never freezes)
    assert _left(bar, task, column) == "0:03:30"
    bar.update(task, completed=100)
    assert _left(bar, task, column) == "0:00:00"


def test_the_time_spent_compiling_is_left_out_and_said(monkeypatch):
    notice = _jit.compile_notice
    monkeypatch.setattr(notice, "depth", 0)
    monkeypatch.setattr(notice, "seconds", 5.0)
    clock = [0.0]
    bar, task, column = _bar(clock)
    bar.start_task(task)
    _left(bar, task, column)  # the task begins with 5 s of compiling behind the process
    monkeypatch.setattr(notice, "depth", 1)
    assert _left(bar, task, column) == "compiling"
    monkeypatch.setattr(notice, "depth", 0)
    monkeypatch.setattr(notice, "seconds", 85.0)  # 80 s of compiling during the task
    clock[0] = 90.0
    bar.update(task, completed=25)
    assert _left(bar, task, column) == "0:00:30"  # 25 done in the 10 s of work, not in 90 s
