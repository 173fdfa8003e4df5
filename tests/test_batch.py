"""tigrid batch on a real Dask LocalCluster of worker processes (issue 12).

One cluster of 2 single-threaded worker processes serves the module; the fault test
restarts a worker and kills three on purpose, so it runs last. Planning functions that inject
faults are defined here and shipped to the workers by value (cloudpickle), since the
workers cannot import this test module.
"""

from __future__ import annotations

import _thread
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import cloudpickle
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tigrid import runtime
from tigrid.cli import main
from tigrid.model.overrides import Param
from tigrid.study import batch

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def client():
    with batch.open_cluster(workers=2) as client:
        yield client


def _copy(tmp_path: Path, name: str, source: str = "shallow_crossing.toml") -> str:
    """A copy of a bundled scenario under another scenario name."""
    text = (SCENARIOS / source).read_text()
    text = re.sub(r'^name = ".*"$', f'name = "{name}"', text, count=1, flags=re.M)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


def _child_env() -> dict[str, str]:
    """This environment with the checkout first on PYTHONPATH, for child processes."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))


def _python(code: str, env: dict[str, str] | None = None) -> list[str]:
    """The words ``python -c code`` prints in a fresh process (which must succeed)."""
    done = subprocess.run([sys.executable, "-c", code], env=env or _child_env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_sweep_rows_equal_sequential_tigrid_plan(client, tmp_path):
    files = [str(SCENARIOS / "shallow_crossing.toml"), str(SCENARIOS / "overtake.toml")]
    tasks = batch.expand(files, [Param.parse("a_max=3,8"), Param.parse("objective=on_time")])
    assert len(tasks) == 4
    out = tmp_path / "out"
    result = batch.run_batch(tasks, out, client, keep_plans=True)
    assert (result.ran, result.failed, result.interrupted) == (4, 0, False)
    rows = pd.read_parquet(out / "results.parquet")
    assert len(rows) == 4  # one controllable object each
    for task in tasks:
        args = [arg for key, value in task.params for arg in ("--param", f"{key}={value}")]
        reference = tmp_path / f"{task.id}.json"
        assert main(["plan", task.file, *args, "-o", str(reference)]) == 0
        expected = json.loads(reference.read_text())
        got = json.loads((out / "plans" / f"{task.id}.json").read_text())
        # Each of the 2 workers initialised Taichi with its share of the cores.
        assert got["settings"]["threads"] == max(1, runtime.available_cores() // 2)
        for mine, theirs in zip(got["objects"], expected["objects"], strict=True):
            assert mine["status"] == theirs["status"]
            assert mine["samples"] == theirs["samples"]
        (obj,) = [o for o in expected["objects"] if o["controllable"]]
        (row,) = rows[rows["task"] == task.id].to_dict("records")
        assert row["params"] == task.label and row["status"] == obj["status"]
        assert row["worker"].startswith("tcp://")
        for column, key in (("arrival", "arrival"), ("delay", "delay"),
                            ("desired_arrival", "desired_arrival"), ("max_abs_a", "max_abs_a"),
                            ("min_clearance", "min_clearance")):
            assert row[column] == pytest.approx(obj[key], rel=0, abs=0), column


def test_files_have_the_documented_columns(client, tmp_path):
    tasks = batch.expand([str(SCENARIOS / "paper_example2.toml")], [])
    batch.run_batch(tasks, tmp_path, client)
    documented = _readme_columns("results")
    assert documented == list(batch.RESULT_COLUMNS)
    assert pq.read_schema(tmp_path / "results.parquet").names == documented
    assert list(pd.read_csv(tmp_path / "results.csv").columns) == documented
    summary = _readme_columns("summary")
    assert summary == list(batch.SUMMARY_COLUMNS)
    assert pq.read_schema(tmp_path / "summary.parquet").names == summary
    assert list(pd.read_csv(tmp_path / "summary.csv").columns) == summary
    rows = pd.read_parquet(tmp_path / "results.parquet")
    assert list(rows["object"]) == [o.name for o in tasks[0].scenario.controllable()]
    assert len(rows) == 2
    assert (rows["max_abs_jerk"] >= 0).all() and rows["total_s"].gt(0).all()


def _readme_columns(table: str) -> list[str]:
    """The column names listed in the README's table of ``table`` (results or summary)."""
    text = (ROOT / "README.md").read_text()
    start = text.index(f"<!-- batch {table} columns -->")
    end = text.index("<!-- end -->", start)
    return re.findall(r"^\| `([a-z_0-9]+)` \|", text[start:end], flags=re.M)


def _fails_for(failing):
    """A planning function that fails the scenarios named in ``failing`` (name -> fault)."""

    def plan(scenario):
        fault = failing.get(scenario.name)
        if fault == "raise":
            raise RuntimeError("injected fault")
        if fault == "hang":
            time.sleep(60)
        if fault == "kill":
            os._exit(1)
        return batch.plan_scenario(scenario)

    return plan


def test_resume_skips_finished_tasks_and_reruns_failed_ones(client, tmp_path):
    files = [_copy(tmp_path, f"s{i}") for i in range(3)]
    out = tmp_path / "out"
    first = batch.run_batch(batch.expand(files[:2], []), out, client,
                            plan=_fails_for({"s1": "raise"}))
    assert (first.ran, first.failed) == (2, 1)
    # Now every plan raises: the finished task must not run again, the rest must.
    second = batch.run_batch(batch.expand(files, []), out, client,
                             plan=_fails_for({f"s{i}": "raise" for i in range(3)}))
    assert (second.tasks, second.skipped, second.ran, second.failed) == (3, 1, 2, 2)
    rows = pd.read_csv(out / "results.csv").set_index("scenario")
    assert rows.loc["s0", "status"] == "unchanged" or rows.loc["s0", "status"] == "planned"
    assert rows.loc["s1", "status"] == rows.loc["s2", "status"] == "failed"
    assert len(batch.Journal(out).read()) == 3


def test_bad_param_is_one_line_before_any_task(tmp_path, capsys):
    out = tmp_path / "never"
    scenario = str(SCENARIOS / "overtake.toml")
    for param, message in (
            ("a_max=2,-1", r"overtake.toml \[a_max=-1\]: object 'robot': key 'a_max': "
                           r"must be > 0"),
            ("amax=2", r"unknown key 'amax' \(did you mean 'a_max'\?\)"),
            ("robt.v_max=20", r"no object named 'robt' \(did you mean 'robot'\?\)"),
            ("objective=soon", r"key 'objective': must be one of")):
        assert main(["batch", scenario, "--param", param, "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.search(message, err), err
    assert not out.exists()


def test_param_values_and_targets(tmp_path):
    assert Param.parse("a_max=2,4.5").values == (2, 4.5)
    assert Param.parse("objective=earliest,on_time").values == ("earliest", "on_time")
    assert Param.parse('after_goal="stay"').values == ("stay",)
    (task,) = batch.expand([str(SCENARIOS / "paper_example1.toml")],
                           [Param.parse("object2.radius=3"), Param.parse("v_max=40"),
                            Param.parse("planning.sample_dt=0.02")])
    objects = {o.name: o for o in task.scenario.objects}
    assert objects["object2"].radius == 3 and objects["object1"].radius != 3
    # An unqualified object key sets every controllable object, never an obstacle.
    assert all(o.v_max == 40 for o in task.scenario.controllable())
    assert all(o.v_max is None for o in task.scenario.uncontrolled())
    assert task.scenario.planning.sample_dt == 0.02
    assert task.command() == ("tigrid report " + str(SCENARIOS / "paper_example1.toml") +
                              " --param object2.radius=3 --param v_max=40 "
                              "--param planning.sample_dt=0.02")


def test_plan_param_equals_the_edited_file(tmp_path):
    # `tigrid plan --param` must plan exactly what the file with that value plans.
    edited = (SCENARIOS / "overtake.toml").read_text().replace("a_max = 6.0", "a_max = 3.0")
    assert edited != (SCENARIOS / "overtake.toml").read_text()
    (tmp_path / "edited.toml").write_text(edited)
    assert main(["plan", str(tmp_path / "edited.toml"), "-o", str(tmp_path / "a.json")]) == 0
    assert main(["plan", str(SCENARIOS / "overtake.toml"), "--param", "a_max=3",
                 "-o", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / f"{n}.json").read_text()) for n in "ab")
    assert [o["samples"] for o in a["objects"]] == [o["samples"] for o in b["objects"]]


def test_scheduler_started_outside(tmp_path):
    dask = Path(sys.executable).parent / "dask"
    env = _child_env()
    address_file = tmp_path / "scheduler.json"
    started = []
    try:
        started.append(subprocess.Popen(
            [str(dask), "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file",
             str(address_file)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(address_file.read_text())["address"]
        started.append(subprocess.Popen(
            [str(dask), "worker", address, "--nthreads", "1", "--no-dashboard"], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "out"
        assert main(["batch", str(SCENARIOS / "shallow_crossing.toml"), "--generate",
                     "crossing", "--count", "2", "--seed", "7", "--param", "a_max=4,6",
                     "--scheduler", address, "-o", str(out)]) == 0
        rows = pd.read_csv(out / "results.csv")
        assert sorted(rows["params"]) == ["a_max=4"] * 3 + ["a_max=6"] * 3
        assert sorted(set(rows["scenario"])) == ["crossing-2-seed7", "crossing-2-seed8",
                                                 "shallow-crossing"]
        assert (out / "scenarios" / "crossing-2-seed8.toml").exists()
        assert set(rows["status"]) <= {"planned", "unchanged"}
        assert rows["worker"].nunique() == 1 and rows["worker"][0].startswith("tcp://")
    finally:
        for proc in reversed(started):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_measure_engine_times_the_same_tasks_three_ways(tmp_path):
    """bench batch: one process (with the same result files), plain processes, the batch."""
    files = [_copy(tmp_path, f"m{k}.toml") for k in range(3)]
    tasks = batch.expand(files[:2], [])
    numbers = batch.measure_engine(tasks, 2, tmp_path / "out", again=batch.expand(files[2:], []))
    assert numbers["tasks"] == 2 and numbers["workers"] == 2
    for key in ("sequential_s", "ceiling_s", "batch_s", "planning_s", "ceiling_planning_s",
                "batch_planning_s"):
        assert numbers[key] > 0, key
    assert numbers["speedup"] == numbers["sequential_s"] / numbers["batch_s"]
    assert numbers["ceiling_speedup"] == numbers["sequential_s"] / numbers["ceiling_s"]
    # Each process pays its kernels once, in its first task: part of the task times.
    for key, total in (("first_task_s", "planning_s"),
                       ("ceiling_first_task_s", "ceiling_planning_s"),
                       ("batch_first_task_s", "batch_planning_s")):
        assert 0 < numbers[key] <= numbers[total], key
    # End to end: the cluster's start, its batch and its stop; not the second batch.
    assert numbers["startup_s"] + numbers["tasks_s"] <= numbers["batch_s"]
    assert numbers["again_tasks"] == 1
    assert numbers["again_speedup"] == numbers["again_sequential_s"] / numbers["again_batch_s"]
    (again,) = batch.expand(files[2:], [])
    for where in (tmp_path / "out" / "again", tmp_path / "out" / "sequential" / "again"):
        assert set(pq.read_table(where / "results.parquet").column("task").to_pylist()) == {
            again.id}
    # The reference wrote what the batch writes, for the same tasks.
    seq = pq.read_table(tmp_path / "out" / "sequential" / "results.parquet").to_pandas()
    ran = pq.read_table(tmp_path / "out" / "results.parquet").to_pandas()
    keys = ["task", "object", "status", "arrival"]
    pd.testing.assert_frame_equal(seq[keys].sort_values(keys).reset_index(drop=True),
                                  ran[keys].sort_values(keys).reset_index(drop=True))


def test_a_task_outside_dask_neither_imports_it_nor_takes_a_worker_address():
    """The sequential reference asks whether it runs on a worker without importing Dask
    (0.3-0.5 s of its wall time), and a process that imported Dask is no worker either."""
    words = _python(textwrap.dedent("""
        import sys
        from tigrid.study import batch
        print(batch._worker_address(), "distributed" in sys.modules)
        import distributed
        print(batch._worker_address())
    """))
    assert words == ["None", "False", "None"]


def test_ctrl_c_writes_what_finished_and_exits_130(tmp_path):
    out = tmp_path / "out"
    env = _child_env()
    # 40 tasks: far from done when two have finished. Its own session: Ctrl-C at a
    # terminal reaches the whole process group, workers included; so does this. SIGINT
    # as at a terminal: a test run started in the background of a shell ignores it, and
    # its children inherit that.
    args = ["batch", str(SCENARIOS), "--param", "a_max=3,4,5,6,7", "--workers", "2",
            "-o", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-c", "import signal, sys; from tigrid.cli import main; "
         "signal.signal(signal.SIGINT, signal.default_int_handler); "
         f"sys.exit(main({args!r}))"], env=env,
        start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out / batch.JOURNAL
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not (
            journal.exists() and len(journal.read_text().splitlines()) >= 2):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr, stderr
    finished = batch.Journal(out).read()
    assert 2 <= len(finished) < 35, (len(finished), stderr)
    rows = pd.read_csv(out / "results.csv")
    assert set(rows["task"]) == set(finished)
    assert f"{len(finished)} task(s) run" in stdout


def test_a_dropped_ctrl_c_still_stops_the_batch():
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT is not Python's own handler here (a background run ignores it)")
    stop = threading.Event()
    with batch._ctrl_c_kept(stop):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass  # as a finalizer drops it
    assert stop.is_set()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_ctrl_c_dropped_in_a_finalizer_is_not_printed(monkeypatch):
    # Python drops a KeyboardInterrupt raised in a finalizer and hands it to
    # sys.unraisablehook, which prints it with a traceback; during a batch that is the
    # user's Ctrl-C, already seen through ``stop``. Other exceptions still reach the hook.
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT is not Python's own handler here (a background run ignores it)")

    class Finalized:
        def __init__(self, error):
            self.error = error

        def __del__(self):
            raise self.error

    reported = []

    def hook(info):
        reported.append(type(info.exc_value).__name__)

    monkeypatch.setattr(sys, "unraisablehook", hook)
    with batch._ctrl_c_kept(threading.Event()):
        Finalized(KeyboardInterrupt())
        Finalized(ValueError("kept"))
    assert reported == ["ValueError"]
    assert sys.unraisablehook is hook
    Finalized(KeyboardInterrupt())
    assert reported == ["ValueError", "KeyboardInterrupt"]


def test_a_task_plans_without_pandas():
    """A worker imports what a task needs: planning never imports pandas (0.4-0.8 s of
    every worker's start here); only the result tables do."""
    code = ("import sys; from tigrid.study import batch; "
            f"[task] = batch.expand([{str(SCENARIOS / 'shallow_crossing.toml')!r}], []); "
            "record = batch.run_task(task); "
            "print(record['ok'], 'pandas' in sys.modules)")
    assert _python(code) == ["True", "False"]


def test_the_result_writer_imports_no_planning():
    """The batch process imports what its result files need while the workers plan:
    pandas, pyarrow, matplotlib, jinja2, but not the planner and Taichi (about a second
    of one core here, for a page that draws tables)."""
    code = ("import sys; from tigrid.study import batch; batch._import_writer(); "
            "print('pandas' in sys.modules, 'taichi' in sys.modules, "
            "any(m.startswith('tigrid.planning') for m in sys.modules))")
    assert _python(code) == ["True", "False", "False"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start: Linux only")
def test_first_workers_are_forks_until_taichi_runs_here():
    """The local cluster's first workers fork this process (they hold its modules)
    unless Taichi or a planner thread runs here; then they start Dask's way."""
    code = textwrap.dedent(f"""
        import sys
        from tigrid.study import batch, families  # noqa: F401 (the fork's marker)
        before = batch._first_start_method()
        with batch.open_cluster(workers=1) as client:
            forked = client.submit(lambda: "tigrid.study.families" in sys.modules).result()
            [task] = batch.expand([{str(SCENARIOS / "shallow_crossing.toml")!r}], [])
            there = client.submit(batch.run_task, task, pure=False).result()
        here = batch.run_task(task)
        same = [r["arrival"] for r in there["rows"]] == [r["arrival"] for r in here["rows"]]
        print(before, forked, same, batch._first_start_method())
        """)
    assert _python(code) == ["fork", "True", "True", "spawn"]
    # A method named in Dask's own configuration is kept.
    env = dict(_child_env(), DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD="spawn")
    assert _python(code, env) == ["spawn", "False", "True", "spawn"]


def test_chunk_sizes_follow_the_task_times():
    assert batch._chunk_size([], 200, 2) == 1  # no time known yet
    assert batch._chunk_size([0.05, 0.05, 0.07], 200, 2) == 6  # 0.3 s of them
    assert batch._chunk_size([0.001], 200, 2) == batch.CHUNK_MAX
    assert batch._chunk_size([5.0], 200, 2) == 1  # long tasks go alone
    assert batch._chunk_size([0.01], 20, 2) == 2  # a quarter of each worker's share
    assert batch._chunk_size([0.01], 7, 2) == 1


def test_a_task_put_back_alone_is_chunked_alone():
    tasks = [batch.Task(f"t{i}", "f", (), None) for i in range(6)]
    queue = batch._Queue(tasks)
    first = queue.take(3)
    assert [t.id for t in first] == ["t0", "t1", "t2"]
    queue.put_back(first, alone=True)
    assert [[t.id for t in queue.take(3)] for _ in range(4)] == \
        [["t0"], ["t1"], ["t2"], ["t3", "t4", "t5"]]
    assert (len(queue), queue.submitted) == (0, 5)


class _Future:
    """What ``_records`` reads of a distributed.Future."""

    def __init__(self, status: str):
        self.status = status

    def cancelled(self) -> bool:
        return self.status == "cancelled"


def test_records_fetched_before_their_worker_died_are_kept(tmp_path):
    # The worker that held a returned chunk's result died (the next task on it killed
    # it): Dask set the future back to pending to compute it again, after its records
    # had been fetched. They are the chunk's, not a fault.
    from distributed import KilledWorker

    tasks = batch.expand([_copy(tmp_path, "a"), _copy(tmp_path, "b")], [])
    records = [batch._record(task, "tcp://w") | {"ok": True} for task in tasks]
    assert batch._records(_Future("pending"), records, tasks) is records
    assert batch._records(_Future("finished"), records, tasks) is records
    # A chunk that Dask gave up on: all of it again, alone; one task alone: failed.
    killed = (KilledWorker, KilledWorker("tigrid-plan-1", "tcp://w", 2), None)
    assert batch._records(_Future("error"), killed, tasks) is None
    (record,) = batch._records(_Future("error"), killed, tasks[:1])
    assert not record["ok"] and "(KilledWorker)" in record["reason"]


def test_a_task_reaching_a_worker_stuck_on_a_timed_out_one_does_not_plan(monkeypatch):
    # The worker's planner thread still runs the task that timed out: the next task must
    # not wait behind it (and be recorded as timed out itself); it waits for the restart
    # and, without one, ends the process, so Dask runs it elsewhere.
    class Ended(Exception):
        pass

    def end(code):
        raise Ended(code)

    waits = []
    monkeypatch.setattr(batch, "_worker_address", lambda: "tcp://127.0.0.1:1")
    monkeypatch.setattr(batch.time, "sleep", waits.append)
    monkeypatch.setattr(batch.os, "_exit", end)
    monkeypatch.setattr(batch._STUCK, "is_set", lambda: True)
    planned = []
    task = batch.Task("t0", "f", (), None)
    with pytest.raises(Ended):
        batch.run_task(task, 1.0, plan=planned.append)
    assert waits == [batch._STUCK_WAIT] and planned == []


def test_a_batch_of_short_tasks_runs_in_chunks(client, tmp_path, monkeypatch):
    # Short whatever the machine's speed: fresh or busy workers take longer per task.
    monkeypatch.setattr(batch, "CHUNK_S", 5.0)
    files = [_copy(tmp_path, f"c{i}") for i in range(24)]
    result = batch.run_batch(batch.expand(files, []), tmp_path / "out", client)
    assert (result.ran, result.failed) == (24, 0)
    assert result.chunks < 24
    assert len(batch.Journal(tmp_path / "out").read()) == 24


def _slow(marks: str):
    """A planning function that takes half a second and then leaves a mark per task."""

    def plan(scenario):
        time.sleep(0.5)
        (Path(marks) / scenario.name).touch()
        return batch.plan_scenario(scenario)

    return plan


def test_ctrl_c_keeps_what_a_running_chunk_finished(client, tmp_path, monkeypatch):
    # One chunk of six slow tasks; Ctrl-C once its first task is done. The chunk ends
    # after the task it is running, and the tasks it finished are journalled and written
    # (before, a chunk's results came only with the whole chunk, and Ctrl-C lost them).
    monkeypatch.setattr(batch, "_chunk_size", lambda times, left, workers: 6)
    files = [_copy(tmp_path, f"s{i}") for i in range(6)]
    marks = tmp_path / "marks"
    marks.mkdir()

    def ctrl_c():
        deadline = time.monotonic() + 60
        while not any(marks.iterdir()) and time.monotonic() < deadline:
            time.sleep(0.02)
        _thread.interrupt_main()

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=ctrl_c, daemon=True).start()
        result = batch.run_batch(batch.expand(files, []), tmp_path / "out", client,
                                 plan=_slow(str(marks)))
    finally:
        signal.signal(signal.SIGINT, previous)
    finished = batch.Journal(tmp_path / "out").read()
    assert result.interrupted
    assert 1 <= len(finished) < 6, len(finished)
    assert all(record["ok"] for record in finished.values())
    assert set(pd.read_csv(tmp_path / "out" / "results.csv")["task"]) == set(finished)


def test_faults_are_recorded_and_the_rest_complete(client, tmp_path, monkeypatch):
    # Last in the module: it restarts one worker and kills six. Chunks of three tasks:
    # a fault inside a chunk costs no other task of it its result. The hang stops its
    # chunk (ok2 and ok3 run later); the kill's chunk dies three times, then each of its
    # tasks runs alone, and only the kill is recorded failed.
    monkeypatch.setattr(batch, "_chunk_size", lambda times, left, workers: 3)
    names = ["ok0", "boom", "ok1", "hang", "ok2", "ok3", "ok4", "kill", "ok5"]
    files = [_copy(tmp_path, name) for name in names]
    out = tmp_path / "out"
    result = batch.run_batch(batch.expand(files, []), out, client, timeout=10.0,
                             plan=_fails_for({"boom": "raise", "hang": "hang", "kill": "kill"}))
    rows = pd.read_csv(out / "results.csv").set_index("scenario")
    assert (result.ran, result.failed) == (9, 3), rows[["status", "reason", "worker"]].to_dict(
        "index")  # every row whole, should it fail
    assert rows.loc["boom", "reason"] == "RuntimeError: injected fault"
    assert rows.loc["hang", "reason"] == "timed out after 10 s (--task-timeout)"
    assert "KilledWorker" in rows.loc["kill", "reason"]
    assert set(rows.loc[[n for n in names if n.startswith("ok")], "status"]) <= \
        {"planned", "unchanged"}
    assert np.isfinite(rows.loc["ok0", "arrival"])
    # The hung task's worker was restarted (a new process), so its sleep really ended. (It
    # may itself be a restart of one the kill task took down: the order is Dask's.)
    after = set(client.scheduler_info(n_workers=-1)["workers"])
    assert rows.loc["hang", "worker"].startswith("tcp://")
    assert rows.loc["hang", "worker"] not in after
    page = (out / "index.html").read_text()
    assert "RuntimeError: injected fault" in page and "timed out after 10 s" in page
    assert f"tigrid report {files[1]}" in page
