"""``tigrid batch``: many scenarios and parameter sweeps on Dask, in chunks of plans.

A batch is the cross product of scenario files and ``--param`` values (:func:`expand`);
each (scenario, parameter combination) is one :class:`Task`, planned by :func:`run_task` on
a Dask worker process; short tasks go several to a Dask task (:func:`run_tasks`, chunks
sized by :func:`_chunk_size`), so that the engine's own cost is paid once per chunk.
:func:`open_cluster` starts a ``distributed.LocalCluster`` of single-threaded worker
processes (or connects to a running scheduler) and gives every worker its share of the
cores for Taichi, initialised once per process by a worker plugin. :func:`run_batch`
submits the chunks, journals every finished task in ``DIR/tasks.jsonl`` as its chunk
returns (so a rerun skips it; after Ctrl-C the chunks running end after their current
task and return what they finished) and writes
the results (:data:`RESULT_COLUMNS`, Parquet and CSV), the summary by parameter
combination (:data:`SUMMARY_COLUMNS`) and ``DIR/index.html``.

Faults are results, not crashes: a task that raises, runs past its timeout (its worker is
restarted, so the hung computation really stops) or kills its worker (Dask's
``KilledWorker`` once ``allowed-failures`` retries are spent) gives rows with status
``failed`` and the reason, and the batch goes on.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import hashlib
import itertools
import json
import logging
import math
import os
import shlex
import shutil
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO
from urllib.parse import urlparse

import numpy as np

from tigrid._version import __version__
from tigrid.errors import ScenarioError
from tigrid.files import check_output_dir, write_atomic
from tigrid.model import overrides
from tigrid.model.plan import Plan, Status
from tigrid.model.scenario import Scenario, parse_scenario, read_toml

if TYPE_CHECKING:  # pandas is imported where a table is made: planning needs none
    import pandas as pd

# One row per (task, controllable object), in this order (documented in the README).
STAGES = ("warmup_s", "stg_s", "solve_s", "trace_s", "profile_s", "verify_s", "total_s")
RESULT_COLUMNS = ("task", "file", "scenario", "params", "object", "priority", "status",
                  "reason", "desired_arrival", "arrival", "delay", "max_abs_a", "max_abs_jerk",
                  "min_clearance", *STAGES, "task_s", "worker")
SUMMARY_COLUMNS = ("params", "tasks", "failed_tasks", "objects", "success_rate", "infeasible",
                   "failed", "delay_p50", "delay_p90", "delay_max", "clearance_min",
                   "clearance_p10", "clearance_p50", "total_s_p50", "task_s_p50")
FAILED = "failed"  # the status of every row of a task that gave no plan
# Worker deaths a task may be part of and still be retried (Dask's default is 3). A task that
# was running beside a fault (on a worker restarted after a timeout) has one strike too.
ALLOWED_FAILURES = 2
JOURNAL = "tasks.jsonl"
# A Dask task plans a chunk of tasks, one after the other (run_tasks): the engine's own CPU
# per Dask task (about 6 ms in the batch process and 6 ms in the worker, on the cores the
# planning uses) is paid once per chunk. A chunk holds about CHUNK_S seconds of planning
# at the median of the last 256 task times, at most CHUNK_MAX tasks (see _chunk_size).
CHUNK_S = 0.3
CHUNK_MAX = 8
# After Ctrl-C the chunks running end after their current task, and the batch waits this
# many seconds at most for them (a second Ctrl-C ends the wait): what they finished is kept.
DRAIN_S = 10.0
# How often the batch looks for returned chunks and a Ctrl-C (seconds).
_POLL_S = 0.02

log = logging.getLogger(__name__)


# -- tasks -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One (scenario file, parameter combination): one plan.

    Attributes
    ----------
    id : str
        12 hex digits from the file, the overridden scenario and tigrid's version: the
        same task in a rerun has the same id.
    file : str
        The scenario file as given.
    params : tuple of (str, value)
        The overrides, in ``--param`` order.
    scenario : Scenario
        The validated scenario with the overrides set.
    """

    id: str
    file: str
    params: tuple[tuple[str, Any], ...]
    scenario: Scenario = field(repr=False)

    @property
    def label(self) -> str:
        """The parameter combination as ``--param`` text (``a_max=2 objective=earliest``)."""
        return overrides.label(dict(self.params))

    def command(self, verb: str = "report") -> str:
        """The shell command that plans (or reports) this task alone."""
        words = ["tigrid", verb, self.file]
        for key, value in self.params:
            words += ["--param", f"{key}={overrides.format_value(value)}"]
        return shlex.join(words)


def scenario_files(inputs: Sequence[str | os.PathLike]) -> list[str]:
    """The scenario files named by ``inputs``: files as given, directories' ``*.toml``."""
    files: list[str] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.toml"))
            if not found:
                raise ScenarioError(f"{item}: no scenario files (*.toml) in this directory")
            files += [str(p) for p in found]
        elif path.exists():
            files.append(str(path))
        else:
            raise ScenarioError(f"{item}: no such scenario file or directory")
    return files


def expand(files: Sequence[str], params: Sequence[overrides.Param]) -> list[Task]:
    """Every (file, parameter combination) task, validated before anything runs.

    Raises
    ------
    ScenarioError
        For an unreadable file or a value the scenario format refuses, naming the file,
        the overrides, the object and the key.
    """
    keys = [p.key for p in params]
    if len(set(keys)) < len(keys):
        raise ScenarioError(f"--param: a key given twice: {', '.join(keys)}")
    tasks, seen = [], set()
    for file in files:
        raw = read_toml(file)
        for values in itertools.product(*(p.values for p in params)):
            combination = dict(zip(keys, values, strict=True))
            source = f"{file} [{overrides.label(combination)}]" if combination else file
            changed = overrides.apply(raw, combination, source)
            scenario = parse_scenario(changed, source=source)
            digest = hashlib.sha256(json.dumps(
                {"file": file, "scenario": changed, "tigrid": __version__},
                sort_keys=True, default=str).encode()).hexdigest()[:12]
            if digest not in seen:
                seen.add(digest)
                tasks.append(Task(digest, file, tuple(combination.items()), scenario))
    return tasks


# -- one task, on a worker ---------------------------------------------------------------

# Taichi compiles kernels only on the thread that initialised it, so a worker process plans
# on one thread of its own, for all its tasks: also one plan at a time per process, whatever
# the worker's thread count; and a task can wait for it with a timeout.
_PLANNER_THREAD: concurrent.futures.ThreadPoolExecutor | None = None
# Set on a worker once a task has timed out there: its planner thread still runs that
# task, and the worker is about to be restarted (see run_task).
_STUCK = threading.Event()
_STUCK_WAIT = 60.0
# Batches interrupted by Ctrl-C, on this worker (see _stop_chunks).
_STOPPED: set[str] = set()


def _planner_thread() -> concurrent.futures.ThreadPoolExecutor:
    global _PLANNER_THREAD
    if _PLANNER_THREAD is None:
        _PLANNER_THREAD = concurrent.futures.ThreadPoolExecutor(1, "tigrid-planner")
    return _PLANNER_THREAD


def run_task(task: Task, timeout: float | None = None, keep_plan: bool = False,
             plan: Callable[[Scenario], Plan] | None = None) -> dict:
    """Plan ``task`` and return its journal record.

    On a Dask worker the plan runs on the worker's planner thread (see
    :func:`open_cluster`); elsewhere, in the calling thread, without a timeout.

    Parameters
    ----------
    task : Task
    timeout : float, optional
        Seconds the planning may take; past it the record says ``timed out`` and asks
        for this worker to be restarted (``restart``), since a running kernel cannot be
        stopped from Python.
    keep_plan : bool
        Put the plan file's text in the record (``plan``).
    plan : callable, optional
        Scenario -> Plan; :func:`plan_scenario` by default.

    Returns
    -------
    dict
        ``task``, ``ok``, ``reason``, ``rows`` (one per controllable object),
        ``task_s``, ``worker``, ``restart`` and ``plan``.
    """
    plan = plan or plan_scenario
    worker = _worker_address()
    record = _record(task, worker or f"pid {os.getpid()}")
    clock = time.perf_counter()
    if worker and _STUCK.is_set():
        # The planner thread still runs a task that timed out, and the batch is
        # restarting this worker: this task waits for that (Dask then runs it elsewhere,
        # as after any worker death) instead of its own timeout behind that task, which
        # would record it as timed out. With no restart in _STUCK_WAIT (a worker without
        # a nanny), the process ends itself.
        time.sleep(_STUCK_WAIT)
        os._exit(3)
    try:
        if worker:
            result, record["task_s"] = _planner_thread().submit(
                _timed, plan, task.scenario).result(timeout)
        else:
            result, record["task_s"] = _timed(plan, task.scenario)
        record["ok"] = True
        record["rows"] = plan_rows(task, result, record["worker"])
        if keep_plan:
            record["plan"] = result.to_json()
    except concurrent.futures.TimeoutError:
        record["reason"] = f"timed out after {timeout:g} s (--task-timeout)"
        record["restart"] = True
        _STUCK.set()
    except Exception as exc:  # a fault in one task is its result, not the batch's end
        record["reason"] = _one_line(exc)
    if not record["ok"]:
        record["task_s"] = time.perf_counter() - clock
        record["rows"] = failed_rows(task, record["reason"], record["worker"], record["task_s"])
    return record


def _record(task: Task, worker: str) -> dict:
    """A task's journal record before anything is known of it: not ok, no rows."""
    return {"task": task.id, "ok": False, "reason": None, "rows": [], "task_s": math.nan,
            "worker": worker, "restart": False, "plan": None}


def run_tasks(tasks: Sequence[Task], timeout: float | None = None, keep_plan: bool = False,
              plan: Callable[[Scenario], Plan] | None = None, batch: str = "") -> list[dict]:
    """:func:`run_task` for each of ``tasks`` in turn (one Dask task, a chunk): their
    records. A task that times out ends the chunk (its worker must be restarted), and so
    does a Ctrl-C of the ``batch`` (:func:`_stop_chunks`) before the next task: the tasks
    after it are not run and get no record."""
    records = []
    for task in tasks:
        if batch in _STOPPED:
            break
        records.append(run_task(task, timeout, keep_plan, plan))
        if records[-1]["restart"]:
            break
    return records


def _stop_chunks(batch: str) -> None:
    """Run on every worker (``Client.run``) after a Ctrl-C of ``batch``: its chunks end
    before their next task, so the batch gets the tasks they finished."""
    _STOPPED.add(batch)


def plan_scenario(scenario: Scenario) -> Plan:
    """The plan ``tigrid plan`` writes for ``scenario`` (the planner verifies what it plans)."""
    from tigrid import pipeline

    return pipeline.run(scenario, verify=False, details=False).plan


def _timed(plan: Callable[[Scenario], Plan], scenario: Scenario) -> tuple[Plan, float]:
    """The plan and its seconds, timed where it runs."""
    clock = time.perf_counter()
    return plan(scenario), time.perf_counter() - clock


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _worker_address() -> str | None:
    """This Dask worker's address; None elsewhere (the sequential reference), where
    Dask is not imported for the question (it costs that process 0.3-0.5 s)."""
    distributed = sys.modules.get("distributed")
    if distributed is None:
        return None
    try:
        return distributed.get_worker().address
    except ValueError:  # Dask imported, but not on one of its workers
        return None


def plan_rows(task: Task, plan: Plan, worker: str) -> list[dict]:
    """The result rows of a planned task: one per controllable object."""
    stages = {key: float(plan.timings.get(key, 0.0)) for key in STAGES}
    rows = []
    for obj in plan.objects:
        if not obj.controllable:
            continue
        clearance = obj.min_clearance
        rows.append({
            "task": task.id, "file": task.file, "scenario": task.scenario.name,
            "params": task.label, "object": obj.name, "priority": obj.priority,
            "status": obj.status.value, "reason": obj.reason,
            "desired_arrival": obj.desired_arrival, "arrival": obj.arrival, "delay": obj.delay,
            "max_abs_a": obj.max_abs_a, "max_abs_jerk": max_abs_jerk(obj.samples),
            "min_clearance": clearance if math.isfinite(clearance) else math.nan,
            **stages, "task_s": math.nan, "worker": worker,
        })
    return rows


def failed_rows(task: Task, reason: str, worker: str, task_s: float) -> list[dict]:
    """The rows of a task that gave no plan: status ``failed`` for each object."""
    return [{
        "task": task.id, "file": task.file, "scenario": task.scenario.name,
        "params": task.label, "object": obj.name, "priority": obj.priority,
        "status": FAILED, "reason": reason, **dict.fromkeys(RESULT_COLUMNS[8:-2], math.nan),
        "task_s": task_s, "worker": worker,
    } for obj in task.scenario.controllable()]


def max_abs_jerk(samples) -> float:
    """Largest |jerk| of the sampled motion.

    From the samples' jerk where the plan carries one, else from ``a`` (constant from a
    sample to the next): the change between neighbouring intervals over the time between
    their midpoints. A profile whose acceleration jumps then shows that jump over one
    sample step.
    """
    jerk = getattr(samples, "j", None)
    if jerk is not None:
        return float(np.abs(jerk).max()) if len(jerk) else 0.0
    a, t = samples.a[:-1], samples.t
    if a.size < 2:
        return 0.0
    mid = 0.5 * (t[:-1] + t[1:])
    return float(np.abs(np.diff(a) / np.diff(mid)).max())


# -- the cluster -------------------------------------------------------------------------


def _worker_plugin_class():
    from distributed.diagnostics.plugin import WorkerPlugin

    class TaichiOnWorker(WorkerPlugin):
        """Initialise Taichi once per worker process with that worker's share of the cores.

        ``per_host`` counts the worker processes on each host; a worker takes its host's
        cores / that count (at least 1), unless its environment sets ``TIGRID_THREADS``.
        ``local``: the workers of tigrid's own cluster, which leave Ctrl-C to the batch
        (it lets the running tasks finish, cancels the rest, writes what finished and stops
        them).
        """

        name = "tigrid-taichi"

        def __init__(self, per_host: dict[str, int], local: bool):
            self.per_host, self.local = per_host, local

        def setup(self, worker) -> None:
            from tigrid import runtime

            if self.local:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            if not os.environ.get("TIGRID_THREADS", "").strip():
                host = urlparse(worker.address).hostname or ""
                share = max(1, runtime.available_cores() // self.per_host.get(host, 1))
                with contextlib.suppress(RuntimeError):  # already initialised: keep it
                    runtime.configure(threads=share)
            _planner_thread().submit(runtime.ensure_init).result()

    return TaichiOnWorker


@contextlib.contextmanager
def open_cluster(scheduler: str | None = None, workers: int | None = None,
                 threads: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: on a new ``LocalCluster`` or on ``scheduler``.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); its workers are used as
        they are. Without it, a ``LocalCluster`` of ``workers`` single-threaded worker
        processes is started here and stopped on exit.
    workers : int, optional
        Worker processes of the local cluster (default: the cores available).
    threads : int, optional
        Taichi threads per worker (default: the host's cores / its worker processes).
    """
    import dask
    from distributed import Client, LocalCluster

    from tigrid import runtime

    with contextlib.ExitStack() as stack:
        if scheduler:
            client = stack.enter_context(Client(scheduler, timeout="10s"))
        else:
            n = workers or runtime.available_cores()
            # One task on a worker at a time (Dask's default saturation queues a second
            # one there): a worker that dies, or is restarted after a timeout, then takes
            # no other task with it. No statistical profiler: it samples every thread
            # 100 times a second whatever CPU share the worker gets. Dask's
            # MALLOC_TRIM_THRESHOLD_=65536 makes glibc return every freed array to the
            # system, which slows planning (numpy temporaries) by a quarter: left out.
            # The engine's own clocks tick slower: on two cores every CPU second the
            # scheduler, nannies and workers spend on them is taken from planning (the
            # event-loop watchdog's 20 ms tick alone costs 4% of a core in the batch
            # process and 3% in each worker; the batch's task phase ran 8-10% faster).
            # Work stealing has nothing to move when every worker holds one task.
            stack.enter_context(dask.config.set(
                {"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                 "distributed.scheduler.worker-saturation": 1.0,
                 "distributed.scheduler.work-stealing": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "2s",
                 "distributed.worker.memory.monitor-interval": "500ms",
                 "distributed.worker.profile.enabled": False,
                 "distributed.nanny.pre-spawn-environ": {
                     key: value for key, value in
                     dask.config.get("distributed.nanny.pre-spawn-environ").items()
                     if key != "MALLOC_TRIM_THRESHOLD_"}}))
            env = {"TIGRID_THREADS": str(threads)} if threads else {}
            # Worker processes started while SIGINT is ignored keep ignoring it (the
            # plugin does the same for restarted ones): Ctrl-C is the batch's to handle.
            with _sigint_ignored(), dask.config.set(
                    {"distributed.worker.multiprocessing-method": _first_start_method()}):
                cluster = stack.enter_context(LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True,
                    dashboard_address=":0" if _has_dashboard() else None,
                    silence_logs=logging.ERROR, env=env))
            client = stack.enter_context(Client(cluster))
        per_host: dict[str, int] = {}
        for info in client.scheduler_info(n_workers=-1)["workers"].values():
            host = urlparse(info["host"] if "://" in info["host"] else
                            f"tcp://{info['host']}").hostname or ""
            per_host[host] = per_host.get(host, 0) + 1
        client.register_plugin(_worker_plugin_class()(per_host, local=not scheduler))
        yield client


def _first_start_method() -> str:
    """How the local cluster's first worker processes start: ``fork`` on Linux while
    this process has neither Taichi running nor a planner thread, unless Dask's own
    configuration (a YAML file or ``DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD``)
    names a method; otherwise that method (Dask's default: ``spawn``).

    A forked worker begins with this process's modules imported: the cluster starts in
    0.15-0.2 s here instead of 1.1 s (two spawned interpreters importing Dask), and
    stops in 0.05-0.09 s instead of 0.3-0.65 s. Only the first start forks, while the
    batch's main thread waits for it; a worker the nanny restarts later (after a timeout
    or a crash) starts Dask's way, in a fresh interpreter.
    """
    import dask

    from tigrid import runtime

    key = "distributed.worker.multiprocessing-method"
    if (sys.platform.startswith("linux") and not runtime.initialized()
            and _PLANNER_THREAD is None
            and dask.config.get(key, None, config=dask.config.collect()) is None):
        return "fork"
    return dask.config.get(key)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _ctrl_c_only_sets(event: threading.Event) -> Iterator[None]:
    """Ctrl-C sets ``event`` and raises nothing (in the main thread; elsewhere no
    KeyboardInterrupt arrives anyway)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: event.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _ctrl_c_kept(stop: threading.Event) -> Iterator[None]:
    """Ctrl-C also sets ``stop``, besides raising KeyboardInterrupt as usual.

    A KeyboardInterrupt that lands while the main thread runs a finalizer (the garbage
    collector calls them wherever it runs) is dropped by Python; the batch loop then
    still sees ``stop``, and the drop is not reported (Python would print it as an
    ignored exception, with a traceback, on the user's Ctrl-C). Only in the main thread,
    and only over Python's own handler (an ignored SIGINT stays ignored).
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return

    def handler(signum, frame):
        stop.set()
        signal.default_int_handler(signum, frame)

    previous_hook = sys.unraisablehook

    def unraisable(info) -> None:
        if not isinstance(info.exc_value, KeyboardInterrupt):
            previous_hook(info)

    signal.signal(signal.SIGINT, handler)
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _has_dashboard() -> bool:
    try:
        import bokeh  # noqa: F401  (the dashboard needs it; Dask does not)
    except ImportError:
        return False
    return True


def dashboard_line(client) -> str:
    """Where the Dask dashboard is, or why there is none."""
    link = client.dashboard_link if (client.cluster is None or _has_dashboard()) else None
    if link:
        return f"dashboard: {link}"
    return "dashboard: not available (it needs bokeh: pip install 'tigrid[dashboard]')"


# -- the batch ---------------------------------------------------------------------------


@dataclass
class BatchResult:
    """What :func:`run_batch` did: ``chunks`` the Dask tasks it submitted (chunks of
    tasks, see :func:`run_tasks`), ``wall_s`` from the first submission to the last file
    written, ``tasks_s`` to the last task's result; ``paths`` keyed ``results``,
    ``results_csv``, ``summary``, ``summary_csv``, ``html``."""

    tasks: int
    ran: int
    skipped: int
    failed: int
    wall_s: float
    tasks_s: float
    interrupted: bool
    paths: dict[str, Path]
    chunks: int = 0


class Journal:
    """``DIR/tasks.jsonl``: one JSON record per finished task, appended as it finishes.

    A line cut short by a crash is ignored on reading; the newest record of a task wins.
    """

    def __init__(self, out_dir: str | os.PathLike):
        self.path = Path(out_dir) / JOURNAL

    def read(self) -> dict[str, dict]:
        records: dict[str, dict] = {}
        if not self.path.exists():
            return records
        for line in self.path.read_text(encoding="utf-8").splitlines():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(record, dict) and "task" in record:
                records[record["task"]] = record
        return records

    def append(self, record: dict) -> None:
        line = json.dumps({k: v for k, v in record.items() if k != "plan"},
                          allow_nan=True, default=str) + "\n"
        # One write on an O_APPEND descriptor: a whole line or, after a crash, a cut one.
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(fd, line.encode("utf-8"))
        finally:
            os.close(fd)


def run_batch(tasks: Sequence[Task], out_dir: str | os.PathLike, client, *,
              timeout: float | None = None, keep_plans: bool = False,
              plan: Callable[[Scenario], Plan] | None = None,
              progress: TextIO | None = None, command: str = "") -> BatchResult:
    """Run ``tasks`` on ``client``'s cluster, skipping those ``out_dir`` already holds.

    The tasks go to the cluster in chunks (one Dask task each, :func:`run_tasks`), sized by
    :func:`_chunk_size` as task times come in, more than twice the workers' threads of them
    in flight (Dask holds the extra ones on its scheduler). A chunk's tasks that a timeout
    stopped run again in later chunks; when a chunk of several tasks kills its workers
    (Dask's ``KilledWorker``), each of its tasks runs again alone, so only the one that
    kills is recorded as failed.

    Every finished task is journalled as soon as its chunk returns. A Ctrl-C sets
    ``interrupted``: the chunks running end after their current task, the batch waits up
    to :data:`DRAIN_S` seconds for them (a second Ctrl-C ends the wait) and journals what
    they finished, and cancels the rest. On return the result files are written from the
    journal for the tasks of this batch that finished.

    Parameters
    ----------
    tasks : sequence of Task
    out_dir : path
        Created if missing.
    client : distributed.Client
    timeout : float, optional
        Seconds per task (``--task-timeout``).
    keep_plans : bool
        Also write ``out_dir/plans/<task>.json``.
    plan : callable, optional
        Scenario -> Plan run by each task; :func:`plan_scenario` by default.
    progress : text stream, optional
        Where the progress bar goes (a terminal: redrawn in place).
    command : str
        The command line, shown on the page.
    """
    out = Path(out_dir)
    check_output_dir(out, ())
    out.mkdir(parents=True, exist_ok=True)
    if keep_plans:
        (out / "plans").mkdir(exist_ok=True)
    journal = Journal(out)
    done = {tid: r for tid, r in journal.read().items() if r.get("ok")}
    todo = [t for t in tasks if t.id not in done]
    bar = Progress(len(tasks), len(tasks) - len(todo), progress)
    clock = time.perf_counter()
    ran = failed = 0
    interrupted = False
    from distributed import as_completed

    queue = _Queue(todo)
    running: dict[Any, list[Task]] = {}
    restarts: list[threading.Thread] = []
    threads = _Threads(client)
    # Results come with the futures: fetched as soon as a chunk is done, before a worker
    # that dies (a task that kills it) can take them along, to be computed again.
    done_futures = as_completed(with_results=True, raise_errors=False)
    preload = None
    stop = threading.Event()
    key = uuid.uuid4().hex  # this batch, on the workers (see _stop_chunks)

    def submit() -> None:
        # More chunks in flight than twice the workers' threads: Dask then holds the
        # extra ones on the scheduler (it queues a group of tasks larger than that) and
        # hands each worker thread one at a time (worker-saturation 1.0) as they free up.
        n = threads.count()
        while queue and len(running) <= 2 * n:
            chunk = queue.take(_chunk_size(queue.times, len(queue), n))
            future = client.submit(run_tasks, chunk, timeout, keep_plans, plan, key,
                                   key=f"tigrid-plan-{queue.submitted}-{chunk[0].id}",
                                   pure=False)
            running[future] = chunk
            done_futures.add(future)

    def take(future, result) -> None:
        """Journal a returned chunk's records; put back the tasks it did not run."""
        nonlocal ran, failed
        chunk = running.pop(future)
        records = _records(future, result, chunk)
        future.release()
        if records is None:  # a chunk that killed workers: its tasks run alone
            queue.put_back(chunk, alone=True)
        else:
            queue.put_back(chunk[len(records):])  # after a timeout
        for record in records or ():
            if record.pop("restart", False):  # in the background: it takes seconds
                restarts.append(threading.Thread(
                    target=_restart, args=(client, record["worker"]), daemon=True))
                restarts[-1].start()
            if keep_plans and record.get("plan"):
                write_atomic(out / "plans" / f"{record['task']}.json", record["plan"])
            journal.append(record)
            if record["ok"]:
                queue.times.append(record["task_s"])
            ran += 1
            failed += not record["ok"]
            bar.update(ok=record["ok"])

    def drain() -> None:
        """After Ctrl-C: the chunks running end after their current task; what they
        finish within DRAIN_S is journalled. A second Ctrl-C ends the wait; meanwhile
        Ctrl-C only says so (it cannot cut a record's journalling short)."""
        again = threading.Event()
        with _ctrl_c_only_sets(again):
            if progress is not None:
                progress.write(f"\ninterrupted: keeping what the running tasks finish (up "
                               f"to {DRAIN_S:g} s; Ctrl-C again to stop now)\n")
                progress.flush()
            # In the background: a worker that does not answer must not hold up the wait.
            threading.Thread(target=client.run, args=(_stop_chunks, key),
                             kwargs={"on_error": "ignore"}, daemon=True).start()
            returned = as_completed(list(running), with_results=True, raise_errors=False)
            deadline = time.monotonic() + DRAIN_S
            for done in _returned(returned, lambda: time.monotonic() < deadline
                                  and not again.is_set()):
                take(*done)
            while returned.has_ready():  # returned as the wait ended
                take(*next(returned))
            client.cancel([f for f in running if not f.done()])

    with _ctrl_c_kept(stop):
        try:
            submit()
            if todo:
                preload = threading.Thread(target=_import_writer, name="tigrid-preload",
                                           daemon=True)
                preload.start()
            for done in _returned(done_futures, lambda: not stop.is_set()):
                take(*done)
                submit()
            if stop.is_set():  # a Ctrl-C whose KeyboardInterrupt was dropped
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True
            drain()
        finally:
            bar.close()
    tasks_s = time.perf_counter() - clock
    try:
        for thread in restarts:
            thread.join()
    except KeyboardInterrupt:  # a second Ctrl-C: the files are still written
        interrupted = True
    if preload is not None:
        preload.join()
    paths = write_outputs(out, tasks, journal.read(), command=command, wall_s=tasks_s)
    return BatchResult(len(tasks), ran, len(tasks) - len(todo), failed,
                       time.perf_counter() - clock, tasks_s, interrupted, paths,
                       queue.submitted)


def _returned(completed, going_on: Callable[[], bool]) -> Iterator[tuple[Any, Any]]:
    """``(future, result)`` from ``completed`` (a ``distributed.as_completed`` with
    results) as they come, until none is left or ``going_on()`` turns false; looked at
    every :data:`_POLL_S` seconds."""
    while not completed.is_empty() and going_on():
        if completed.has_ready():
            yield next(completed)
        else:
            time.sleep(_POLL_S)


def _import_writer() -> None:
    """Import what :func:`write_outputs` needs (pandas, pyarrow, matplotlib, jinja2:
    about 1.2 s here) while the workers plan, not after the last task. This process only
    waits for results then; on two busy cores the imports take CPU from the workers, but
    less than they would add after the last result (measured: see the README)."""
    import pyarrow.parquet  # noqa: F401

    import tigrid.report.batch  # noqa: F401


class _Queue:
    """The tasks not yet submitted, in order, and the planning times of those finished
    (``times``); a task put back after its chunk killed workers runs alone."""

    def __init__(self, tasks: Sequence[Task]):
        self.tasks: collections.deque[Task] = collections.deque(tasks)
        self.alone: set[str] = set()
        self.times: list[float] = []
        self.submitted = 0

    def __len__(self) -> int:
        return len(self.tasks)

    def take(self, size: int) -> list[Task]:
        """The next chunk: up to ``size`` tasks, or one that runs alone."""
        chunk = [self.tasks.popleft()]
        while (len(chunk) < size and self.tasks and chunk[0].id not in self.alone
               and self.tasks[0].id not in self.alone):
            chunk.append(self.tasks.popleft())
        self.submitted += 1
        return chunk

    def put_back(self, tasks: Sequence[Task], alone: bool = False) -> None:
        """``tasks`` first again (their chunk did not run them)."""
        self.tasks.extendleft(reversed(tasks))
        if alone:
            self.alone.update(task.id for task in tasks)


def _chunk_size(times: Sequence[float], left: int, workers: int) -> int:
    """Tasks in the next chunk: one until a task time is known, then about
    :data:`CHUNK_S` of planning at the median of the last 256 task times, at most
    :data:`CHUNK_MAX`, and at most a quarter of each worker's share of the ``left`` tasks,
    so chunks shrink to single tasks towards the end and the workers finish together."""
    if not times:
        return 1
    typical = max(float(np.median(times[-256:])), 1e-3)
    return max(1, min(CHUNK_MAX, round(CHUNK_S / typical), left // (4 * workers)))


class _Threads:
    """The cluster's worker threads, asked of the scheduler at most once a second
    (workers of a cluster of one's own may join while the batch runs)."""

    def __init__(self, client):
        self.client, self.known, self.asked = client, 1, -math.inf

    def count(self) -> int:
        if time.monotonic() - self.asked >= 1.0:
            self.asked = time.monotonic()
            workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
            self.known = max(1, sum(int(w.get("nthreads", 1)) for w in workers))
        return self.known


def _records(future, result, chunk: Sequence[Task]) -> list[dict] | None:
    """The chunk's records from its ``future`` and the ``result`` fetched with it, also
    when Dask gave up on it; None when a chunk of several tasks failed as a whole (it
    killed its workers: which task did is not known, so each runs again alone).

    The result tells, not the future's status: a worker that dies after the chunk's
    records were fetched takes the future's key with it, and Dask sets the future back to
    pending to compute it again (released here, it is not).
    """
    from distributed import KilledWorker

    if isinstance(result, list):  # run_tasks' records
        return result
    # An erred future's result is (type, exception, traceback); a cancelled one's, the
    # CancelledError.
    exc = result[1] if isinstance(result, tuple) else result
    if len(chunk) > 1 and not future.cancelled():
        return None  # the fault is one task's: each runs again alone
    if isinstance(exc, KilledWorker):
        reason = (f"its worker died {ALLOWED_FAILURES + 1} time(s) while running it "
                  f"(KilledWorker)")
    else:  # an engine fault reported for this task
        reason = f"engine: {_one_line(exc)}"
    return [_record(task, "") | {"reason": reason, "rows": failed_rows(task, reason, "", math.nan)}
            for task in chunk]


def _restart(client, worker: str) -> None:
    """Restart a worker whose task timed out: its kernel cannot be stopped otherwise."""
    try:
        client.restart_workers([worker], raise_for_error=False)
    except Exception as exc:  # the batch goes on on the other workers
        log.warning("could not restart worker %s: %s", worker, exc)


def run_sequential(tasks: Sequence[Task], plan: Callable[[Scenario], Plan] | None = None
                   ) -> list[dict]:
    """The records of ``tasks`` planned one after the other in this process (a reference
    for the engine's overhead and speed-up; no timeout, no journal)."""
    return [run_task(task, None, False, plan) for task in tasks]


# -- results -----------------------------------------------------------------------------


def results_table(records: Sequence[dict]) -> pd.DataFrame:
    """One row per (task, controllable object), columns :data:`RESULT_COLUMNS`."""
    import pandas as pd

    rows = []
    for record in records:
        for row in record["rows"]:
            rows.append({**row, "task_s": record.get("task_s", math.nan),
                         "worker": row.get("worker") or record.get("worker", "")})
    table = pd.DataFrame(rows, columns=list(RESULT_COLUMNS))
    for column in ("desired_arrival", "arrival", "delay", "max_abs_a", "max_abs_jerk",
                   "min_clearance", *STAGES, "task_s"):
        table[column] = pd.to_numeric(table[column], errors="coerce").astype(float)
    table["priority"] = table["priority"].astype("Int64")
    for column in ("task", "file", "scenario", "params", "object", "status", "reason", "worker"):
        table[column] = table[column].astype("string")
    return table


def summarize(results: pd.DataFrame) -> pd.DataFrame:
    """One row per parameter combination, columns :data:`SUMMARY_COLUMNS`.

    ``success_rate``: the share of objects planned or unchanged; ``delay_*`` and
    ``clearance_*``: quantiles over those objects; ``failed``: objects of failed tasks.
    """
    import pandas as pd

    out = []
    for params, group in results.groupby("params", sort=False, dropna=False):
        ok = group[group["status"].isin([Status.PLANNED.value, Status.UNCHANGED.value])]
        delay, clearance = ok["delay"].dropna(), ok["min_clearance"].dropna()
        per_task = group.drop_duplicates("task")

        def q(series, p):
            return float(series.quantile(p)) if len(series) else math.nan

        out.append({
            "params": params, "tasks": int(per_task.shape[0]),
            "failed_tasks": int((per_task["status"] == FAILED).sum()),
            "objects": int(group.shape[0]),
            "success_rate": len(ok) / len(group) if len(group) else math.nan,
            "infeasible": int((group["status"] == Status.INFEASIBLE.value).sum()),
            "failed": int((group["status"] == FAILED).sum()),
            "delay_p50": q(delay, 0.5), "delay_p90": q(delay, 0.9),
            "delay_max": float(delay.max()) if len(delay) else math.nan,
            "clearance_min": float(clearance.min()) if len(clearance) else math.nan,
            "clearance_p10": q(clearance, 0.1), "clearance_p50": q(clearance, 0.5),
            "total_s_p50": q(per_task["total_s"].dropna(), 0.5),
            "task_s_p50": q(per_task["task_s"].dropna(), 0.5),
        })
    return pd.DataFrame(out, columns=list(SUMMARY_COLUMNS))


def write_outputs(out_dir: str | os.PathLike, tasks: Sequence[Task], records: dict[str, dict],
                  *, command: str = "", wall_s: float = math.nan) -> dict[str, Path]:
    """Write the results, the summary and ``index.html`` for the finished ``tasks``."""
    out = Path(out_dir)
    finished = [records[t.id] for t in tasks if t.id in records]
    results = results_table(finished)
    summary = summarize(results)
    paths = {"results": out / "results.parquet", "results_csv": out / "results.csv",
             "summary": out / "summary.parquet", "summary_csv": out / "summary.csv",
             "html": out / "index.html"}
    write_atomic(paths["results"], _parquet(results))
    write_atomic(paths["results_csv"], results.to_csv(index=False))
    write_atomic(paths["summary"], _parquet(summary))
    write_atomic(paths["summary_csv"], summary.to_csv(index=False))
    from tigrid.report.batch import render_batch_page

    commands = {t.id: t.command() for t in tasks}
    write_atomic(paths["html"], render_batch_page(
        results, summary, commands, total_tasks=len(tasks), command=command, wall_s=wall_s))
    return paths


def _parquet(table: pd.DataFrame) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pandas(table, preserve_index=False), sink)
    return sink.getvalue().to_pybytes()


# -- progress ----------------------------------------------------------------------------


class Progress:
    """A progress bar: tasks done and failed, rate, ETA; redrawn in place on a terminal,
    otherwise one line at the end."""

    def __init__(self, total: int, skipped: int, stream: TextIO | None, width: int = 24):
        self.total, self.skipped, self.stream, self.width = total, skipped, stream, width
        self.done = self.failed = 0
        self.started = self.drawn = time.perf_counter()
        self.live = bool(stream) and getattr(stream, "isatty", lambda: False)()

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += not ok
        now = time.perf_counter()
        if self.live and (now - self.drawn > 0.2 or self.done + self.skipped == self.total):
            self.drawn = now
            self.stream.write("\r" + self.line())
            self.stream.flush()

    def line(self) -> str:
        finished = self.done + self.skipped
        filled = int(self.width * finished / max(self.total, 1))
        elapsed = time.perf_counter() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = self.total - finished
        eta = f"{left / rate:.0f} s" if rate > 0 else "-"
        resumed = f", {self.skipped} resumed" if self.skipped else ""
        return (f"[{'#' * filled}{'.' * (self.width - filled)}] {finished}/{self.total} "
                f"done, {self.failed} failed{resumed}, {rate:.1f} tasks/s, ETA {eta}   ")

    def close(self) -> None:
        if self.stream:
            self.stream.write(("\r" if self.live else "") + self.line() + "\n")
            self.stream.flush()


# -- the engine against one process ------------------------------------------------------


def measure_engine(tasks: Sequence[Task], workers: int, out_dir: str | os.PathLike,
                   threads: int | None = None, again: Sequence[Task] = ()
                   ) -> dict[str, float]:
    """Time ``tasks`` three ways, then ``again`` two ways (a benchmark; nothing asserts on
    it). 1 and 2 run in fresh processes, so each pays its own imports and Taichi start-up,
    and this one never starts Taichi, as under ``tigrid batch`` (see
    :func:`_first_start_method`).

    1. *One process*: one after the other in a fresh process, then the same result
       files as a batch writes (in ``out_dir/sequential``): what a user gets without an
       engine (timed from the moment that process has imported this module).
    2. *Plain processes* (the machine's ceiling): ``workers`` fresh processes without
       any engine, each planning its share of the tasks (every ``workers``-th one) and
       Taichi's start-up; no result files. Two busy processes on two cores do not run
       as fast as one alone (shared caches, memory, a virtual machine's host): this is
       the most a pool of processes gets here.
    3. *Batch*: :func:`open_cluster` and :func:`run_batch` end to end on a new
       ``LocalCluster`` of ``workers`` processes (cluster start, Taichi on every worker,
       the tasks, the result files, the cluster's stop).

    Then, if given, the tasks ``again`` (other scenarios, so that no cache of the first
    tasks helps) in the process of 1 after its tasks and on the cluster of 3 after its
    batch, each with its result files (``out_dir/sequential/again``, ``out_dir/again``):
    processes that have compiled their kernels and made their first imports, as the
    workers of a cluster that outlives a batch have (``--scheduler``).

    Returns
    -------
    dict
        ``sequential_s``, ``ceiling_s``, ``batch_s`` (wall times of 1-3);
        ``speedup`` = ``sequential_s / batch_s``; ``ceiling_speedup`` =
        ``sequential_s / ceiling_s``; ``startup_s``: the cluster start with Taichi ready
        on every worker; ``tasks_s``: first submission to last result;
        ``tasks_speedup``: ``sequential_s / tasks_s``; ``planning_s``,
        ``ceiling_planning_s``, ``batch_planning_s``: the sum of the tasks' own times in
        1-3 (their growth from 1 is what running side by side costs each task);
        ``overhead_per_task_s``: worker time spent on anything but planning, per task,
        ``(workers * tasks_s - batch_planning_s) / tasks``; ``first_task_s``,
        ``ceiling_first_task_s``, ``batch_first_task_s``: the first task of each process
        (the mean over the processes of 2 and the batch's workers), after Taichi's
        start-up: it pays what every process pays once, the kernels' compilation (Taichi
        builds their IR from their Python and machine code from its offline cache in
        every process) and the planner's first imports. With ``again``:
        ``again_sequential_s`` and ``again_batch_s``, their wall times (tasks and
        result files), and ``again_speedup``, the first over the second.
    """
    if not tasks:
        raise ValueError("measure_engine needs at least one task")
    out = Path(out_dir)
    (out / "sequential").mkdir(parents=True, exist_ok=True)
    with _fresh_processes(1) as pool:
        one = pool.submit(_one_process, tasks, again, out / "sequential", threads).result()
    ceiling, ceiling_planning, ceiling_first = _plain_processes(tasks, workers, threads or 1)
    journal = out / JOURNAL
    journal.unlink(missing_ok=True)  # every task runs
    clock = time.perf_counter()
    with open_cluster(workers=workers, threads=threads or 1) as client:
        client.wait_for_workers(workers)
        startup = time.perf_counter() - clock
        result = run_batch(tasks, out, client)
        batch = time.perf_counter() - clock
        _all_finished(result)
        if again:
            shutil.rmtree(out / "again", ignore_errors=True)  # every task runs
            rerun = run_batch(again, out / "again", client)
            _all_finished(rerun)
        stopping = time.perf_counter()
    batch += time.perf_counter() - stopping  # the cluster's stop
    records = Journal(out).read()
    batch_planning = float(sum(r["task_s"] for r in records.values()))
    # A worker runs one task at a time and its chunks return in the order they ran, the
    # journal keeps that order: a worker's first record is its first task.
    firsts: dict[str, float] = {}
    for record in records.values():
        firsts.setdefault(record["worker"], record["task_s"])
    numbers = {
        "tasks": len(tasks), "workers": workers, "sequential_s": one["wall_s"],
        "ceiling_s": ceiling, "batch_s": batch, "speedup": one["wall_s"] / batch,
        "ceiling_speedup": one["wall_s"] / ceiling, "startup_s": startup,
        "tasks_s": result.tasks_s, "tasks_speedup": one["wall_s"] / result.tasks_s,
        "planning_s": one["planning_s"], "ceiling_planning_s": ceiling_planning,
        "batch_planning_s": batch_planning,
        "overhead_per_task_s": (workers * result.tasks_s - batch_planning) / len(tasks),
        "first_task_s": one["first_task_s"], "ceiling_first_task_s": ceiling_first,
        "batch_first_task_s": float(np.mean(list(firsts.values())))}
    if again:
        numbers |= {"again_tasks": len(again), "again_sequential_s": one["again_s"],
                    "again_batch_s": rerun.wall_s,
                    "again_speedup": one["again_s"] / rerun.wall_s}
    return numbers


def _all_finished(result: BatchResult) -> None:
    """RuntimeError naming the page of a batch of the bench whose tasks did not all
    finish."""
    if result.failed:
        raise RuntimeError(f"{result.failed} task(s) failed: see {result.paths['html']}")


def _fresh_processes(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A pool of ``workers`` fresh interpreters (spawned, as Dask starts its workers)."""
    import multiprocessing

    return concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=multiprocessing.get_context("spawn"))


def _one_process(tasks: Sequence[Task], again: Sequence[Task], out_dir: Path,
                 threads: int | None) -> dict[str, float]:
    """In a fresh process: Taichi's start-up, the tasks one after the other and their
    result files (``wall_s`` for all three, ``planning_s`` the sum of the task times,
    ``first_task_s`` the first one's); then, if any, the tasks ``again`` and their files
    in ``out_dir/again`` (``again_s``)."""
    from tigrid import runtime

    if threads:
        runtime.configure(threads=threads)

    def planned(batch: Sequence[Task], where: Path) -> list[dict]:
        records = run_sequential(batch)
        write_outputs(where, batch, {r["task"]: r for r in records})
        return records

    clock = time.perf_counter()
    runtime.ensure_init()
    records = planned(tasks, out_dir)
    numbers = {"wall_s": time.perf_counter() - clock,
               "planning_s": float(sum(r["task_s"] for r in records)),
               "first_task_s": records[0]["task_s"]}
    if again:
        clock = time.perf_counter()
        (out_dir / "again").mkdir(exist_ok=True)
        planned(again, out_dir / "again")
        numbers["again_s"] = time.perf_counter() - clock
    return numbers


def _plain_processes(tasks: Sequence[Task], workers: int, threads: int
                     ) -> tuple[float, float, float]:
    """Wall time of ``workers`` fresh processes planning every ``workers``-th task each
    (Taichi's start-up included), the sum of the task times and the mean of each
    process's first task time."""
    shares = [list(tasks[k::workers]) for k in range(workers)]
    clock = time.perf_counter()
    with _fresh_processes(workers) as pool:
        times = [t for t in pool.map(_plan_share, shares, [threads] * workers) if t]
    return (time.perf_counter() - clock, float(sum(map(sum, times))),
            float(np.mean([t[0] for t in times])))


def _plan_share(tasks: Sequence[Task], threads: int) -> list[float]:
    """In a plain worker process: Taichi on ``threads`` threads, then the tasks' times."""
    from tigrid import runtime

    runtime.configure(threads=threads)
    runtime.ensure_init()
    return [record["task_s"] for record in run_sequential(tasks)]
