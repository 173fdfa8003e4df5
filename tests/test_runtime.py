"""tigrid.runtime: the one lazy ti.init and its settings."""

import json
import os
import subprocess
import sys

import pytest

from tigrid import runtime


def test_unknown_arch_lists_the_valid_ones():
    valid = r"unknown arch 'tpu'; valid: cpu, cuda, vulkan, metal, gpu"
    with pytest.raises(ValueError, match=valid):
        runtime.configure(arch="tpu")


@pytest.mark.parametrize("threads", [0, -2, "many", True])
def test_threads_must_be_a_positive_integer(threads):
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        runtime.configure(threads=threads)


def test_environment_is_read_and_checked(monkeypatch):
    monkeypatch.setenv("TIGRID_ARCH", "CUDA")
    monkeypatch.setenv("TIGRID_THREADS", "3")
    monkeypatch.setitem(runtime._requested, "arch", None)
    monkeypatch.setitem(runtime._requested, "threads", None)
    assert runtime._resolve() == {"arch": "cuda", "threads": 3}
    monkeypatch.setenv("TIGRID_ARCH", "opencl")
    with pytest.raises(ValueError, match=r"TIGRID_ARCH: unknown arch 'opencl'"):
        runtime._resolve()
    monkeypatch.setenv("TIGRID_ARCH", "")
    monkeypatch.setenv("TIGRID_THREADS", "0")
    with pytest.raises(ValueError, match=r"TIGRID_THREADS: threads must be a positive integer"):
        runtime._resolve()
    monkeypatch.delenv("TIGRID_THREADS")
    assert runtime._resolve() == {"arch": "cpu", "threads": runtime.available_cores()}


def test_init_is_once_and_settings_cannot_change_after():
    runtime.ensure_init()
    runtime.ensure_init()  # idempotent
    active = runtime.settings()
    assert runtime.initialized() and active["backend"]
    runtime.configure(arch=active["arch"], threads=active["threads"])  # same: a no-op
    with pytest.raises(RuntimeError, match="already initialised with threads="):
        runtime.configure(threads=active["threads"] + 1)
    assert runtime.settings() == active


_MAPPED = """
import ctypes
import numpy as np
from tigrid import runtime

class Info(ctypes.Structure):  # glibc's struct mallinfo2
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
asked = runtime.keep_freed_memory()
for _ in range(3):
    a = np.ones(2**20)  # 8 MB
    mapped = libc.mallinfo2().hblkhd  # bytes in blocks of their own mapping
    del a
kept = libc.mallinfo2().fordblks  # free bytes kept in the heap
print(asked, mapped, kept)
"""


def _allocator(env: dict) -> tuple[bool, int, int]:
    """In a fresh process: whether tigrid asked glibc, the bytes mapped on their own while
    an 8 MB array lives (its third allocation), and the free bytes kept after its free."""
    environ = {k: v for k, v in os.environ.items() if k not in runtime._MALLOC_ENV}
    out = subprocess.run([sys.executable, "-c", _MAPPED], env={**environ, **env},
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0] == "True", int(out[1]), int(out[2])


@pytest.mark.skipif(not runtime.keep_freed_memory(), reason="glibc's mallopt only")
def test_freed_memory_is_reused_unless_the_environment_says_otherwise():
    asked, mapped, kept = _allocator({})
    # The array comes from the heap and its memory stays there after the free.
    assert asked and mapped < 4 * 2**20 and kept >= 8 * 2**20
    # Dask's setting: every array of more than 128 KB gets a mapping of its own, which the
    # free hands back (so the next one is page-faulted in again).
    asked, mapped, kept = _allocator({"MALLOC_TRIM_THRESHOLD_": "65536"})
    assert not asked and mapped >= 8 * 2**20 and kept < 4 * 2**20


@pytest.mark.parametrize(("mode", "threads", "cores", "wanted"), [
    ("", 2, 2, True), ("auto", 2, 2, True), ("auto", 2, 4, False), ("1", 2, 4, True),
    ("0", 2, 2, False), ("1", 1, 2, False), ("1", 3, 2, False)])
def test_workers_are_pinned_when_they_take_every_core_or_when_asked(
        monkeypatch, mode, threads, cores, wanted):
    monkeypatch.setenv("TIGRID_PIN_THREADS", mode)
    monkeypatch.setattr(runtime, "available_cores", lambda: cores)
    assert runtime._pin_wanted(threads) is (wanted and hasattr(os, "sched_setaffinity"))


def test_a_bad_pin_setting_names_the_variable(monkeypatch):
    monkeypatch.setenv("TIGRID_PIN_THREADS", "yes")
    with pytest.raises(ValueError, match=r"TIGRID_PIN_THREADS: must be 0, 1 or auto, got 'yes'"):
        runtime._resolve()


_PINNED = """
import json, os, threading
import numpy as np
from tigrid import runtime

# A thread of the caller's own, busy (numpy's products leave the GIL) while Taichi starts.
stop, ids = threading.Event(), []
def busy():
    ids.append(threading.get_native_id())
    a = np.ones((300, 300))
    while not stop.is_set():
        a @ a
other = threading.Thread(target=busy)
other.start()
while not ids:
    pass
runtime.ensure_init()
me = threading.get_native_id()
masks = [os.sched_getaffinity(int(tid)) for tid in os.listdir("/proc/self/task")
         if int(tid) not in (me, ids[0])]
kept = os.sched_getaffinity(ids[0]) == os.sched_getaffinity(0)
stop.set()
other.join()
print(json.dumps([list(runtime.pinned()), sorted(min(m) for m in masks if len(m) == 1), kept]))
"""


def _can_pin() -> bool:
    """Linux, two cores, each thread's CPU time in /proc, and affinity ours to set."""
    if runtime.available_cores() < 2 or not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, os.sched_getaffinity(0))
    except OSError:
        return False
    return os.path.exists(f"/proc/self/task/{os.getpid()}/schedstat")


@pytest.mark.skipif(not _can_pin(), reason="pinning needs Linux, two cores and /proc")
@pytest.mark.parametrize("mode", ["1", "0"])
def test_each_worker_thread_gets_a_core_of_its_own(mode):
    env = dict(os.environ, TIGRID_THREADS="2", TIGRID_PIN_THREADS=mode)
    out = subprocess.run([sys.executable, "-c", _PINNED], env=env, capture_output=True,
                         text=True, check=True).stdout
    pinned, alone, kept = json.loads(out.strip().splitlines()[-1])
    cpus = sorted(os.sched_getaffinity(0))[:2]
    # Pinned: two threads (Taichi's workers), one on each of the first two cores; never
    # the caller's busy thread.
    assert (pinned, alone, kept) == ((cpus, cpus, True) if mode == "1" else ([], [], True))
