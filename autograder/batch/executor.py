"""Grade a batch of submissions: serially, on a local process pool, or on Dask.

:func:`grade_batch` is the scalable front of the autograder::

    submissions (folder | LMS zip | one notebook)
      --collect--> SubmissionTask per student           (coordinator)
      --grade_one--> SubmissionResult                   (workers: untrusted work, throw-away dirs)
      --merge--> nbgrader gradebook + course folders    (coordinator: autograder.course.gradebook)
      --> GradeRow per student

Where ``grade_one`` runs:

* ``workers=1``: in this process, one submission after the other;
* ``workers=N`` (default: ``os.cpu_count()``): a ``ProcessPoolExecutor`` of N
  *spawned* processes; each imports nbgrader, nbconvert and numpy once in
  its initializer, so start-up is paid once per worker, not per submission.
  At most N tasks are in flight. If a worker process dies (a crash, the OOM
  killer) the pool is rebuilt; the tasks that were in flight are retried one
  at a time, so the one that kills its worker again is identified and gets
  ``failed to grade: internal error: ...`` while every other is graded. A
  task running past its wall-time guard is treated the same way;
* ``scheduler="tcp://host:port"`` (or a ``distributed.Client``, or
  ``"local"`` for a local cluster of ``workers`` processes): the same task
  function through ``client.map``; the notebook's bytes travel with the task,
  so Dask workers on other machines need only the kit installed and the
  course built (``course-kit build``) at the same path. Results are merged as
  they complete; a task whose worker is lost too often (Dask's
  ``KilledWorker``) or that raises gets a failed row.

Workers never touch the main gradebook: results are merged by the calling
process only. A progress bar with an ETA goes to stderr (tqdm) when stderr is
a terminal, or always with ``progress="always"``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from autograder.grading.worker import Limits, SubmissionResult, SubmissionTask, grade_one
from autograder.notebook import notebooks as nbs
from autograder.notebook.nbview import view
from autograder.paths import REPO_ROOT, Layout
from autograder.reporting.report import GradeRow, failed_row, table_row

__all__ = ["grade_batch", "run_tasks", "to_row", "Limits", "SubmissionTask", "SubmissionResult"]

#: Extra seconds on top of a task's wall-time limit before the coordinator gives up on it.
GUARD_SECONDS = 120.0


# --------------------------------------------------------------------------- #
# the task function (runs in workers)
# --------------------------------------------------------------------------- #
def internal_failure(task: SubmissionTask, message: str, seconds: float = 0.0) -> SubmissionResult:
    """A ``failed to grade: internal error ...`` result for ``task``."""
    return failed_row(
        task.student,
        task.assignment,
        f"internal error: {message}",
        seconds=seconds,
        origin=task.origin,
        late=task.late,
    )


def grade_task(task: SubmissionTask, task_fn: Callable | None = None) -> SubmissionResult:
    """Grade one task; never raises (an exception becomes an internal-error result)."""
    fn = task_fn or grade_one
    start = time.perf_counter()
    try:
        return fn(task)
    except Exception as exc:  # noqa: BLE001
        return internal_failure(task, f"{type(exc).__name__}: {exc}", time.perf_counter() - start)


def grade_remote(
    task: SubmissionTask, payload: bytes | None, task_fn: Callable | None = None
) -> SubmissionResult:
    """The Dask task: write the shipped notebook locally, then :func:`grade_task`."""
    if payload is None:
        return grade_task(task, task_fn)
    with tempfile.TemporaryDirectory(prefix="course-kit-dask-") as tmp:
        name = task.notebook.name if task.notebook else f"{task.assignment}.ipynb"
        local = Path(tmp) / name
        local.write_bytes(payload)
        return grade_task(dataclasses.replace(task, notebook=local), task_fn)


def warm_up(root: str | None = None) -> None:
    """Pool initializer: pay the imports (nbgrader, nbconvert, numpy) once per worker, and
    start the sandbox zygote with the setup imports of the course at ``root`` (default: this
    repository), the course the pool grades: a toy course's pool imports no torch."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    import nbclient  # noqa: F401
    import nbconvert  # noqa: F401
    import nbgrader.apps
    import nbgrader.preprocessors  # noqa: F401
    import numpy  # noqa: F401

    from autograder.course import nbgrader_config

    nbgrader_config._put_interpreter_tools_on_path()
    from autograder.grading import worker

    worker.warm_up(Path(root) if root else None)


# --------------------------------------------------------------------------- #
# runners: yield (index, result) as tasks complete
# --------------------------------------------------------------------------- #
def _run_serial(tasks: list[SubmissionTask], task_fn) -> Iterator[tuple[int, SubmissionResult]]:
    for i, task in enumerate(tasks):
        yield i, grade_task(task, task_fn)


def _guard(task: SubmissionTask) -> float:
    return float(getattr(task.limits, "wall_seconds", 150)) + GUARD_SECONDS


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except Exception:  # noqa: BLE001
            pass


def _noop() -> None:
    return None


def start_pool(
    workers: int,
    max_tasks_per_child: int | None = None,
    context: str = "spawn",
    root: str | Path | None = None,
) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, started and warming up now.

    Start it before other set-up work: the workers import nbgrader while the
    coordinator builds the release and collects the submissions. ``root``: the
    course it will grade (:func:`warm_up`; default: this repository).
    """
    ctx = multiprocessing.get_context(context)
    kwargs: dict[str, Any] = (
        {"max_tasks_per_child": max_tasks_per_child} if max_tasks_per_child else {}
    )
    init = warm_up if root is None else functools.partial(warm_up, str(root))
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=init, **kwargs)
    # processes start on demand (one per submit): start them all now
    pool._course_kit_warm = [pool.submit(_noop) for _ in range(workers)]  # type: ignore[attr-defined]
    return pool


def _wait_warm(pool: ProcessPoolExecutor, timeout: float = 600.0) -> None:
    """Wait until every worker has started and warmed up (start-up is not grading time)."""
    warm = getattr(pool, "_course_kit_warm", [])
    if warm:
        wait(warm, timeout=timeout)


def _run_pool(
    tasks: list[SubmissionTask],
    workers: int,
    task_fn,
    max_tasks_per_child: int | None = None,
    pool: ProcessPoolExecutor | None = None,
    keep: bool = False,
) -> Iterator[tuple[int, SubmissionResult]]:
    """A process pool with at most ``workers`` tasks in flight and crash attribution.

    ``keep``: leave the given ``pool`` running at the end (the caller shuts it
    down); a pool rebuilt after a crash is always shut down here.
    """

    roots = {getattr(t, "root", None) for t in tasks}
    root = roots.pop() if len(roots) == 1 else None  # the course graded: its zygote preloads

    def new_pool() -> ProcessPoolExecutor:
        return start_pool(workers, max_tasks_per_child, root=root)

    pending: deque[int] = deque(range(len(tasks)))
    suspects: deque[int] = deque()  # in flight when a worker died: retried alone
    inflight: dict[Future, tuple[int, float]] = {}
    pool = pool or new_pool()
    _wait_warm(pool)

    def submit(queue: deque[int]) -> bool:
        """Submit the head of ``queue``; False if the pool is broken (the task stays queued)."""
        assert pool is not None  # set above; a closure does not see the narrowing
        try:
            fut = pool.submit(grade_task, tasks[queue[0]], task_fn)
        except (BrokenProcessPool, RuntimeError):
            return False
        inflight[fut] = (queue.popleft(), time.monotonic())
        return True

    try:
        while pending or suspects or inflight:
            if pool is None:
                pool = new_pool()
                _wait_warm(pool)
            ok = True
            if suspects:
                if not inflight:
                    ok = submit(suspects)
            else:
                while ok and pending and len(inflight) < workers:
                    ok = submit(pending)
            if not ok and not inflight:  # broke while idle: nobody to blame
                pool.shutdown(wait=False, cancel_futures=True)
                pool, keep = None, False
                continue
            now = time.monotonic()
            deadline = min(t0 + _guard(tasks[i]) for i, t0 in inflight.values())
            done, _ = wait(
                list(inflight), timeout=max(0.0, deadline - now), return_when=FIRST_COMPLETED
            )
            timed_out = not done
            if timed_out:
                _kill_pool(pool)  # a hung worker: every in-flight task is now broken
                wait(list(inflight))
                done = set(inflight)
            broken = []
            solo = len(inflight) == 1
            ready: list[tuple[int, SubmissionResult]] = []
            for fut in list(done):
                i, t0 = inflight.pop(fut)
                try:
                    ready.append((i, fut.result()))
                except BrokenProcessPool:
                    broken.append((i, t0))
                except Exception as exc:  # noqa: BLE001  (pickling errors and the like)
                    ready.append((i, internal_failure(tasks[i], f"{type(exc).__name__}: {exc}")))
            if not (broken or timed_out or suspects):
                # refill before handing the results over: the workers grade on while
                # the caller merges them into the gradebook (measured: 1.70x -> see
                # docs/benchmarks.md for 2 workers vs serial)
                while pending and len(inflight) < workers and submit(pending):
                    pass
            yield from ready
            if broken or timed_out:
                # the pool is unusable: collect what else was in flight
                wait(list(inflight))
                for fut, (i, t0) in list(inflight.items()):
                    try:
                        yield i, fut.result()
                    except Exception:  # noqa: BLE001
                        broken.append((i, t0))
                inflight.clear()
                pool.shutdown(wait=True, cancel_futures=True)
                pool, keep = None, False
                for i, t0 in broken:
                    if solo:  # it was alone: it is the one that killed its worker
                        what = (
                            f"grading took longer than {_guard(tasks[i]):.0f} s and was stopped"
                            if timed_out
                            else "the worker process grading this submission died"
                        )
                        yield i, internal_failure(tasks[i], what, time.monotonic() - t0)
                    else:
                        suspects.append(i)
    finally:
        if pool is not None and not keep:  # every result is in: do not wait for the exit
            pool.shutdown(wait=False, cancel_futures=True)


def _run_dask(
    tasks: list[SubmissionTask], scheduler, workers: int, task_fn
) -> Iterator[tuple[int, SubmissionResult]]:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if isinstance(scheduler, Client):
        client, own = scheduler, False
    elif scheduler == "local":
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client, own = Client(cluster), True
    else:
        client, own = Client(scheduler, timeout=60), True
    try:
        payloads = [
            t.notebook.read_bytes() if t.notebook and t.notebook.is_file() else None for t in tasks
        ]
        futures = client.map(
            grade_remote,
            tasks,
            payloads,
            task_fn=task_fn,
            pure=False,
            key=[f"grade-{t.assignment}-{t.student}-{os.getpid()}-{time.time_ns()}" for t in tasks],
        )
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            i = index[fut.key]
            result = None
            if fut.status == "finished":
                try:
                    result = fut.result()
                except Exception as exc:  # noqa: BLE001
                    err = exc
            else:
                err = fut.exception()
            if result is None:
                kind = type(err).__name__
                what = (
                    "the Dask worker grading it was lost"
                    if kind == "KilledWorker"
                    else "the Dask task failed"
                )
                result = internal_failure(tasks[i], f"{what} ({kind}: {str(err)[:300]})")
            fut.release()  # results can be large: do not keep them on the cluster
            yield i, result
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()


def run_tasks(
    tasks: list[SubmissionTask],
    *,
    workers: int | None = None,
    scheduler=None,
    task_fn: Callable | None = None,
    max_tasks_per_child: int | None = None,
    pool: ProcessPoolExecutor | None = None,
    keep_pool: bool = False,
) -> Iterator[tuple[int, SubmissionResult]]:
    """Run ``grade_one`` (or ``task_fn``) over ``tasks``; yield ``(index, result)`` as they finish.

    ``task_fn`` must be importable by the workers (a module-level function);
    ``pool`` is an already started :func:`start_pool`: every task goes to it,
    and it is shut down at the end unless ``keep_pool`` (then the caller does).
    """
    workers = max(1, workers or os.cpu_count() or 1)
    if scheduler is not None:
        runner = _run_dask(tasks, scheduler, workers, task_fn) if tasks else iter(())
    elif pool is not None and tasks:
        return _run_pool(tasks, workers, task_fn, max_tasks_per_child, pool, keep=keep_pool)
    elif workers == 1 or len(tasks) <= 1:
        runner = _run_serial(tasks, task_fn)
    else:
        return _run_pool(tasks, workers, task_fn, max_tasks_per_child, pool)
    if pool is not None and not keep_pool:
        pool.shutdown(wait=False, cancel_futures=True)
    return runner


# --------------------------------------------------------------------------- #
# rows
# --------------------------------------------------------------------------- #
def to_row(task: SubmissionTask, result: SubmissionResult, maxima: dict[str, float]) -> GradeRow:
    """The table row of one result (``maxima``: the release's points per exercise).

    See :func:`autograder.reporting.report.table_row`: the late mark and pending manual
    points go into the reason, the artefacts (notebook, feedback) are dropped.
    """
    return table_row(result, maxima, late=task.late, origin=task.origin)


def _progress_bar(total: int, progress, label: str):
    """A tqdm bar on stderr, or ``None`` (``progress``: True = if a TTY, "always", False)."""
    if not progress or total == 0:
        return None
    if progress != "always" and not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(
        total=total, desc=label, unit="sub", file=sys.stderr, dynamic_ncols=True, smoothing=0.2
    )


# --------------------------------------------------------------------------- #
# the batch
# --------------------------------------------------------------------------- #
def _needs_build(assignment: str, layout: Layout, rebuild: bool | None) -> bool:
    """Whether :func:`grade_batch` regenerates the release first (see its ``rebuild``)."""
    from autograder.course.errors import StaleRelease
    from autograder.course.release import check_built

    if rebuild is not None:
        built = layout.course_release(assignment) / f"{assignment}.ipynb"
        return rebuild or not built.is_file()
    try:
        check_built(assignment, layout.root)
    except StaleRelease:
        return True
    return False


def grade_batch(
    assignment: str,
    submissions_path: str | Path | Sequence[str | Path],
    *,
    root: str | Path = REPO_ROOT,
    workers: int | None = None,
    scheduler=None,
    db_url: str | None = None,
    progress: bool | str = True,
    feedback: bool = True,
    rebuild: bool | None = None,
    limits: Limits | None = None,
    task_fn: Callable | None = None,
    max_tasks_per_child: int | None = None,
    say: Callable[[str], None] | None = None,
    pool: ProcessPoolExecutor | None = None,
) -> list[GradeRow]:
    """Autograde every submission of ``assignment`` at ``submissions_path``.

    Args:
        assignment: assignment name (``solutions/<a>/``).
        submissions_path: folder, LMS zip or single notebook
            (:func:`autograder.grading.submissions.collect`), or a list of them
            (graded as one batch; a student found again replaces the earlier one).
        root: repository root (the course is ``<root>/build/course``).
        workers: processes grading at once (default: ``os.cpu_count()``; 1 = in process);
            never more than the notebooks to grade, so one notebook is graded in process.
        scheduler: a Dask scheduler address ``"tcp://host:8786"``, a
            ``distributed.Client``, or ``"local"`` (a local cluster of
            ``workers`` processes); ``None`` = local pool.
        db_url: nbgrader database URL (default: the course's SQLite gradebook);
            ``postgresql://...`` for several graders at once.
        progress: progress bar with ETA on stderr: ``True`` (when stderr is a
            terminal), ``"always"`` or ``False``.
        feedback: store the feedback HTML under ``feedback/``.
        rebuild: regenerate the nbgrader source and release first: ``None`` (default) when
            the built release is missing or not current
            (:func:`autograder.course.release.check_built`: the master, its files or the
            committed release changed since ``course-kit build``), ``True`` always,
            ``False`` only when it is missing (``course-kit grade`` checks it beforehand).
        limits: resource limits per submission (default: the worker's defaults).
        task_fn: replaces ``grade_one`` (tests; must be importable by workers).
        max_tasks_per_child: recycle pool workers after that many submissions.
        say: called with one line per graded submission (e.g. ``print``).
        pool: a running :func:`start_pool` to grade on (left running: the
            main job grades every assignment's sample class on one pool).

    Returns:
        One :class:`GradeRow` per student, sorted by student id.
    """
    from autograder.course import gradebook
    from autograder.course.release import build_source, generate_release

    layout = Layout(root)
    workers = max(1, workers or os.cpu_count() or 1)
    inputs = (
        list(submissions_path) if isinstance(submissions_path, list | tuple) else [submissions_path]
    )
    rows: list[GradeRow] = []
    with tempfile.TemporaryDirectory(prefix="course-kit-batch-") as work:
        subs = _collect_all(inputs, assignment, Path(work))
        # a pool no larger than the notebooks to grade (malformed ones fail before a sandbox):
        # one notebook is graded here, without starting (and warming up) worker processes
        gradable = sum(s.problem is None for s in subs)
        local = workers if scheduler is not None else max(1, min(workers, gradable))
        with _pool_for(pool, local, scheduler, max_tasks_per_child, layout.root) as (
            pool,
            keep_pool,
        ):
            if _needs_build(assignment, layout, rebuild):
                build_source(assignment, root)
                generate_release(assignment, root)
            release = nbs.read_notebook(layout.course_release(assignment) / f"{assignment}.ipynb")
            maxima = view(release).max_points()
            db_url = gradebook.normalise_url(db_url or layout.gradebook_url)
            gradebook.sync_assignment(assignment, root, db_url)
            extra: dict[str, Any] = {"limits": limits} if limits is not None else {}
            tasks = [
                SubmissionTask(
                    assignment=assignment,
                    student=s.student_id,
                    notebook=s.path,
                    problem=s.problem,
                    root=layout.root,
                    late=s.late,
                    origin=s.origin,
                    **extra,
                )
                for s in subs
            ]
            bar = _progress_bar(len(tasks), progress, assignment)
            t0 = time.perf_counter()

            def done(task: SubmissionTask, result: SubmissionResult) -> None:
                row = to_row(task, result, maxima)
                rows.append(row)
                if bar is not None:
                    bar.set_postfix_str(f"{row.student_id}: {_short(row)}", refresh=False)
                    bar.update(1)
                if say:
                    say(
                        f"  {assignment}: {row.student_id:<24} {row.status:<16} "
                        f"{_short(row)} ({row.seconds:.1f} s)"
                    )

            try:
                with gradebook.open_gradebook(db_url) as gb:
                    merger = ChunkedMerge(gb, layout, feedback, done)
                    try:
                        for i, result in run_tasks(
                            tasks,
                            workers=local,
                            scheduler=scheduler,
                            task_fn=task_fn,
                            max_tasks_per_child=max_tasks_per_child,
                            pool=pool,
                            keep_pool=keep_pool,
                        ):
                            merger.add(tasks[i], _checked(tasks[i], result))
                    finally:
                        merger.commit()
            finally:
                if bar is not None:
                    bar.close()
            if say and tasks:
                wall = time.perf_counter() - t0
                say(
                    f"  {assignment}: {len(tasks)} submission(s) in {wall:.1f} s "
                    f"({len(tasks) / wall * 60:.1f}/min)"
                )
    return sorted(rows, key=lambda r: r.student_id)


def _collect_all(inputs: list, assignment: str, work: Path) -> list:
    """The submissions found in ``inputs``; a student found again replaces the earlier one."""
    from autograder.grading.submissions import collect

    by_student: dict[str, object] = {}
    for n, path in enumerate(inputs):
        scratch = work / f"in{n}"
        scratch.mkdir()
        for sub in collect(path, assignment, scratch):
            by_student.pop(sub.student_id, None)
            by_student[sub.student_id] = sub
    return list(by_student.values())


@contextlib.contextmanager
def _pool_for(pool, workers, scheduler, max_tasks_per_child, root):
    """Yield ``(pool, keep_pool)``: the caller's pool (left running), or one started here for
    ``workers > 1`` without a scheduler (shut down at the end), or ``None`` (serial/Dask)."""
    if pool is not None:
        yield pool, True
        return
    own = None
    if workers > 1 and scheduler is None:
        own = start_pool(workers, max_tasks_per_child, root=root)
    try:
        yield own, False
    finally:
        if own is not None:
            own.shutdown(wait=False, cancel_futures=True)


#: Results merged per gradebook transaction (see :class:`ChunkedMerge`) ...
MERGE_CHUNK = 25
#: ... but committed at least this often (seconds), so the formgrader sees progress.
MERGE_SECONDS = 5.0


class _ChunkAborted(Exception):
    """A rollback inside a chunk: the chunk's merges are gone and are redone one by one."""


class ChunkedMerge:
    """Merge results into the gradebook, one transaction per chunk of results.

    nbgrader's ``Gradebook`` commits after each of its calls (several per
    submission); on the coordinator, the only writer, those commits dominate
    the merge (measured on M1 results: 0.40 s per submission into SQLite and
    0.63 s into PostgreSQL with nbgrader's commits, 0.10-0.17 s and 0.19-0.33 s
    chunked; ``docs/grading_at_scale.md``). Within a chunk
    ``gb.db.commit`` only flushes; the chunk is committed after
    :data:`MERGE_CHUNK` results or :data:`MERGE_SECONDS` seconds, and only
    then are its rows reported (``done(task, result)``). If anything goes
    wrong inside a chunk (a failing merge, a conflict that makes the merge
    roll back, a failing commit), the chunk is rolled back and its results
    are merged again one at a time with nbgrader's own commits, exactly as
    before; a result that still cannot be merged becomes a failed row.
    """

    def __init__(
        self,
        gb,
        layout: Layout,
        feedback: bool,
        done: Callable,
        chunk: int = MERGE_CHUNK,
        seconds: float = MERGE_SECONDS,
    ):
        self.gb, self.layout, self.feedback, self.done = gb, layout, feedback, done
        self.chunk, self.seconds = chunk, seconds
        self.pending: list[tuple[SubmissionTask, SubmissionResult]] = []
        self.started = time.monotonic()

    def add(self, task: SubmissionTask, result: SubmissionResult) -> None:
        if not self.pending:
            self.started = time.monotonic()
        self.pending.append((task, result))
        try:
            self._deferred(lambda: self._merge(task, result))
        except Exception:  # noqa: BLE001  (the chunk is redone one by one)
            self._redo()
            return
        if len(self.pending) >= self.chunk or time.monotonic() - self.started >= self.seconds:
            self.commit()

    def commit(self) -> None:
        if not self.pending:
            return
        try:
            self.gb.db.commit()
        except Exception:  # noqa: BLE001
            self._redo()
            return
        for task, result in self.pending:
            self.done(task, result)
        self.pending = []

    def _merge(self, task: SubmissionTask, result: SubmissionResult) -> None:
        from autograder.course import gradebook

        gradebook.merge_result(
            self.gb, self.layout, result, submitted=task.notebook, feedback=self.feedback
        )

    def _deferred(self, fn) -> None:
        """Run ``fn`` with the session's commits turned into flushes.

        A rollback aborts the chunk, except the precautionary one after a
        lookup that found nothing (nbgrader's ``MissingEntry``: no statement
        failed, the session is fine, e.g. a student graded for the first time).
        """
        from nbgrader.api import MissingEntry

        db = self.gb.db
        commit, rollback = db.commit, db.rollback

        def aborted():
            if isinstance(sys.exc_info()[1], MissingEntry):
                return
            rollback()
            raise _ChunkAborted

        db.commit, db.rollback = db.flush, aborted
        try:
            fn()
        finally:
            db.commit, db.rollback = commit, rollback

    def _redo(self) -> None:
        """Roll the chunk back and merge its results one at a time (nbgrader's commits)."""
        from autograder.course import gradebook

        self.gb.db.rollback()
        for task, result in self.pending:
            try:
                self._merge(task, result)
            except Exception as exc:  # noqa: BLE001  (the batch goes on)
                self.gb.db.rollback()
                result = internal_failure(
                    task,
                    f"merging into the gradebook failed: {type(exc).__name__}: {exc}",
                    result.seconds,
                )
                try:
                    gradebook.merge_result(self.gb, self.layout, result)  # clear what is stale
                except Exception:  # noqa: BLE001
                    self.gb.db.rollback()
            self.done(task, result)
        self.pending = []


def _short(row: GradeRow) -> str:
    if row.graded and row.score is not None:
        return f"{round(row.score, 2):g}/{row.max_score:g}"
    return row.reason[:60]


def _checked(task: SubmissionTask, result) -> SubmissionResult:
    """Trust nothing about a result's identity: it must be this task's."""
    if not isinstance(result, SubmissionResult):
        return internal_failure(task, f"the worker returned {type(result).__name__}")
    if (result.student, result.assignment) != (task.student, task.assignment):
        return internal_failure(
            task, f"the worker returned the result of {result.student}/{result.assignment}"
        )
    return result
