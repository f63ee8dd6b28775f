"""A progress bar for long calls, on stderr and gone when done: the one the API's ``progress=`` options share;
and the time-left column every bar of biotrack shows."""

import contextlib
import datetime
import time


@contextlib.contextmanager
def progress_bar(progress, title, total):
    """Yields the function to call as work finishes, ``done(item, amount=1)``: with ``progress=True`` one
    that advances a bar of ``total`` on stderr; with a function, that function called with ``item``; with
    None, one that does nothing."""
    if progress is True:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn

        columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), TaskProgressColumn(), remaining_column())
        with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
            task = bar.add_task(title, total=total)
            yield lambda item, amount=1: bar.advance(task, amount)
    elif progress is None or progress is False:
        yield lambda item, amount=1: None
    elif callable(progress):
        yield lambda item, amount=1: progress(item)
    else:
        raise ValueError(f"progress must be True, False, None or a function, got {progress!r}")


def remaining_column():
    """rich's column of the time left, from the pace of all the work the task has done, the time spent compiling
    left out: while kernels compile it says "compiling". (rich's own column keeps the pace of the last few
    advances: it showed 24 s left while a compile held the bar for 89 s, and swung by hours between cells of
    different sizes.) rich is imported here, on a bar's first use."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    from .. import _jit

    class Remaining(ProgressColumn):
        max_refresh = 0.5

        def __init__(self):
            super().__init__()
            self.compiled_before = {}  # task id -> the seconds spent compiling when it began

        def render(self, task):
            notice = _jit.compile_notice
            compiling = notice.depth > 0
            compiled = notice.seconds + (time.perf_counter() - notice.started if compiling else 0.0)
            before = self.compiled_before.setdefault(task.id, compiled)
            if task.finished:
                return Text("0:00:00", style="progress.remaining")
            if compiling:
                return Text("compiling", style="progress.remaining")
            working = (task.elapsed or 0.0) - (compiled - before)
            if not task.completed or task.total is None or working <= 0:
                return Text("-:--:--", style="progress.remaining")
            left = (task.total - task.completed) * working / task.completed
            return Text(str(datetime.timedelta(seconds=round(left))), style="progress.remaining")

    return Remaining()
