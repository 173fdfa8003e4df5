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

# Taichi 1.7 hands each CPU thread a contiguous chunk of a range-for of at least this many
# iterations (as tigrid.planning.eikonal.relax.CHUNK).
_CHUNK = 512


def _thread_cpu_ns() -> dict[int, int]:
    """Each thread of this process: its CPU time so far (ns), from /proc."""
    out = {}
    for name in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            with open(f"/proc/self/task/{name}/schedstat") as handle:
                out[int(name)] = int(handle.read().split()[0])
    return out


def pin_workers(threads: int, tries: int = 20) -> tuple[int, ...]:
    """Pin Taichi's CPU worker threads (``threads`` of them, Taichi initialised) one to
    each of the first CPUs of this process's affinity set; returns those CPUs, in order,
    or ``()`` when the workers could not be told apart.

    The workers are the threads, other than this one, that run a kernel of ``threads``
    equal parts. Since Linux may at first queue two of them on one CPU (one then runs
    both parts), the kernel runs up to ``tries`` times until exactly ``threads`` threads
    took part. Each run takes about 1 ms per part here.
    """
    sink = ti.field(ti.f64, shape=threads)

    @ti.kernel
    def parts(n: ti.i32, steps: ti.i32):
        for k in range(n):
            x = ti.cast(k, ti.f64)
            for _ in range(steps):
                x = ti.sqrt(x + 1.0)
            sink[k % threads] += x

    me = threading.get_native_id()
    parts(threads, 1)  # compiled
    ti.sync()
    for _ in range(tries):
        before = _thread_cpu_ns()
        parts(threads * _CHUNK, 300)
        ti.sync()
        after = _thread_cpu_ns()
        spent = {tid: ns - before.get(tid, 0) for tid, ns in after.items() if tid != me}
        busiest = max(spent.values(), default=0)
        workers = sorted(tid for tid, ns in spent.items() if ns > busiest / 4)
        if len(workers) == threads:
            cpus = sorted(os.sched_getaffinity(0))[:threads]
            for tid, cpu in zip(workers, cpus, strict=True):
                os.sched_setaffinity(tid, {cpu})
            return tuple(cpus)
    return ()
