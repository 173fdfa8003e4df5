"""Taichi's CPU worker threads, one per CPU (:func:`pin_workers`; see tigrid.runtime).

Taichi keeps a pool of worker threads that sleep between kernel launches. Woken for a
launch, two of them are at times queued on one CPU while the other CPU idles, and the
launch then runs on one core until the scheduler moves one (measured on the 2-core
development machine: a 3.7 ms kernel of two equal halves took 7.4 ms in every other launch of
the first 8-16 after a process started, and 3.7 ms in every launch with the workers
pinned). Pinned, each worker has a CPU of its own from the first launch on.
"""

import contextlib
import os
import threading

import taichi as ti

from tigrid.runtime import CPU_CHUNK


def threads_now() -> set[int]:
    """The native ids of this process's threads."""
    return {int(name) for name in os.listdir("/proc/self/task")}


def _thread_cpu_ns() -> dict[int, int]:
    """Each thread of this process: its CPU time so far (ns), from /proc."""
    out = {}
    for name in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            with open(f"/proc/self/task/{name}/schedstat") as handle:
                out[int(name)] = int(handle.read().split()[0])
    return out


def pin_workers(threads: int, older: set[int], tries: int = 10) -> tuple[int, ...]:
    """Pin Taichi's CPU worker threads (``threads`` of them, Taichi initialised) one to
    each of the first CPUs of this process's affinity set; returns those CPUs, in order,
    or ``()`` when the workers could not be told apart.

    The workers are the threads started since ``older`` (the process's threads before
    ``ti.init``: no thread of the caller's own can be taken for one) that run a kernel of
    ``threads`` equal parts, each of which waits (a million turns of a loop, about 20 ms
    here) until every part has started: even a worker queued behind another on a busy
    core then takes part. A thread took part when it spent at least half of what one part
    alone costs (timed first). The kernel runs up to ``tries`` times until exactly
    ``threads`` threads did; each run takes about 1 ms per part here, and more when it
    waited.
    """
    sink = ti.field(ti.f64, shape=threads)
    started = ti.field(ti.i32, shape=())

    @ti.kernel
    def parts(n: ti.i32, steps: ti.i32, patience: ti.i32):
        for k in range(n):
            if k % CPU_CHUNK == 0:  # a part's first iteration: wait for the others
                ti.atomic_add(started[None], 1)
                waited = 0
                while ti.atomic_or(started[None], 0) < threads and waited < patience:
                    waited += 1
            x = ti.cast(k, ti.f64)
            for _ in range(steps):
                x = ti.sqrt(x + 1.0)
            sink[k % threads] += x

    older = older | {threading.get_native_id()}

    def spent(n: int, patience: int) -> dict[int, int]:
        """Each newer thread's CPU time (ns) over one run of ``parts`` of ``n`` parts (on
        the CPU a kernel has returned when it is done)."""
        started[None] = 0
        before = _thread_cpu_ns()
        parts(n * CPU_CHUNK, 300, patience)
        return {tid: ns - before.get(tid, 0) for tid, ns in _thread_cpu_ns().items()
                if tid not in older}

    spent(1, 0)  # compiled
    # What one part costs a thread that runs it (waiting makes a worker's time longer only).
    part = max(spent(1, 0).values(), default=0)
    for _ in range(tries):
        workers = sorted(tid for tid, ns in spent(threads, 1_000_000).items() if ns > part / 2)
        if len(workers) == threads:
            allowed = os.sched_getaffinity(0)
            cpus = sorted(allowed)[:threads]
            try:
                for tid, cpu in zip(workers, cpus, strict=True):
                    os.sched_setaffinity(tid, {cpu})
            except OSError:  # a thread gone, or affinity not ours to set: none pinned
                for tid in workers:
                    with contextlib.suppress(OSError):
                        os.sched_setaffinity(tid, allowed)
                return ()
            return tuple(cpus)
    return ()
