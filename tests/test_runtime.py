"""tigrid.runtime: the one lazy ti.init and its settings."""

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


_FAULTS = """
import resource, sys
import numpy as np
from tigrid import runtime
asked = runtime.keep_freed_memory()
faults = []
for _ in range(6):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(2**20)  # 8 MB, freed at once
    del a
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(asked, min(faults[2:]))
"""


def _faults_of_a_reused_array(env: dict) -> tuple[bool, int]:
    import os
    import subprocess
    import sys

    environ = {k: v for k, v in os.environ.items() if k not in runtime._MALLOC_ENV}
    out = subprocess.run([sys.executable, "-c", _FAULTS], env={**environ, **env},
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(not runtime.keep_freed_memory(), reason="glibc's mallopt only")
def test_freed_memory_is_reused_unless_the_environment_says_otherwise():
    asked, faults = _faults_of_a_reused_array({})
    assert asked and faults < 32  # the array's pages come back without faults
    asked, faults = _faults_of_a_reused_array({"MALLOC_TRIM_THRESHOLD_": "65536"})
    # Dask's setting: every array is faulted in again (~500 faults for 8 MB here).
    assert not asked and faults >= 256
