"""The one place that initialises Taichi.

Taichi is initialised lazily, once per process, the first time a kernel is needed
(:func:`ensure_init`). Settings come from, in order of precedence, :func:`configure`
(the CLI's ``--arch`` / ``--threads``), the environment (``TIGRID_ARCH``,
``TIGRID_THREADS``) and the defaults (``cpu``, all cores available to the process).
Kernels are compiled in float64 and the offline cache is on, so a second process
reuses the first one's compiled kernels. On glibc the same call asks the allocator to keep
freed memory (:func:`keep_freed_memory`). On Linux, when Taichi's CPU threads are as many
as the cores the process may use, it pins each of its worker threads to a core of its own
(``TIGRID_PIN_THREADS``: ``auto``, the default; ``1`` also with fewer threads than cores;
``0`` never; :func:`pinned`, and :mod:`tigrid._affinity` for why).
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import logging
import os
import platform

# Taichi prints a banner on import and on ti.init; tigrid's stdout carries JSON and tables.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")

log = logging.getLogger(__name__)

ARCHS = ("cpu", "cuda", "vulkan", "metal", "gpu")
_CPU_BACKENDS = {"x64": "cpu", "arm64": "cpu"}

# glibc's mallopt parameters, and the values set (the largest mmap threshold glibc takes on
# 64-bit hosts).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 * 2**20
_TRIM_THRESHOLD = 256 * 2**20
_MALLOC_ENV = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_")

# Taichi 1.7 cuts a CPU range-for into parts of at least this many contiguous iterations,
# which its threads take one after the other from a shared counter (the relaxation's
# workers and _affinity's kernel each sit at the start of a part).
CPU_CHUNK = 512

_requested: dict = {"arch": None, "threads": None}
_active: dict | None = None  # the settings ti.init ran with; None before init
_pinned: tuple[int, ...] = ()  # the CPUs Taichi's worker threads were pinned to


def _where(source: str | None) -> str:
    # The environment variable a value came from, or nothing for an argument.
    return f"{source}: " if source else ""


def _check_arch(arch, source: str | None = None) -> str:
    name = str(arch).strip().lower()
    if name not in ARCHS:
        raise ValueError(f"{_where(source)}unknown arch {arch!r}; valid: {', '.join(ARCHS)}")
    return name


def _check_threads(threads, source: str | None = None) -> int:
    try:
        n = int(str(threads).strip()) if not isinstance(threads, int) else threads
    except ValueError:
        raise ValueError(f"{_where(source)}threads must be a positive integer, "
                         f"got {threads!r}") from None
    if isinstance(threads, bool) or n < 1:
        raise ValueError(f"{_where(source)}threads must be a positive integer, got {threads!r}")
    return n


def available_cores() -> int:
    """Cores this process may run on (affinity-aware)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def configure(arch: str | None = None, threads: int | None = None) -> None:
    """Choose the Taichi backend and CPU thread count before the first kernel runs.

    ``None`` leaves a setting to the environment / default. After Taichi is
    initialised, asking for different settings raises ``RuntimeError`` (Taichi cannot
    be re-initialised without discarding every field); asking for the active ones is
    a no-op.
    """
    new = dict(_requested)
    if arch is not None:
        new["arch"] = _check_arch(arch)
    if threads is not None:
        new["threads"] = _check_threads(threads)
    if _active is not None:
        for key in ("arch", "threads"):
            if new[key] is not None and new[key] != _active[key]:
                raise RuntimeError(
                    f"Taichi is already initialised with {key}={_active[key]!r}; "
                    f"cannot change it to {new[key]!r} in this process"
                )
    _requested.update(new)


def _resolve() -> dict:
    arch = _requested["arch"]
    if arch is None:
        env = os.environ.get("TIGRID_ARCH", "").strip()
        arch = _check_arch(env, "TIGRID_ARCH") if env else "cpu"
    threads = _requested["threads"]
    if threads is None:
        env = os.environ.get("TIGRID_THREADS", "").strip()
        threads = _check_threads(env, "TIGRID_THREADS") if env else available_cores()
    _pin_mode()  # checked with the others
    return {"arch": arch, "threads": threads}


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed memory in the process; True when it was asked.

    Planning allocates and frees numpy arrays of a few MB at every step (an STG's masks
    and speeds, a front's fields). By default glibc maps each one afresh and unmaps it on
    free, or trims it off the heap, so every array is page-faulted in again: a tenth of
    paper_example2's plan time on the development machine. With mmap threshold 32 MB
    and trim threshold 256 MB the freed pages are reused instead. Nothing is done when
    the environment sets any of :data:`_MALLOC_ENV` (the user's choice stands), or
    off glibc.
    """
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    if any(os.environ.get(name) for name in _MALLOC_ENV):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    return bool(libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
                and libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))


def ensure_init() -> None:
    """Initialise Taichi once per process (idempotent), after
    :func:`keep_freed_memory`; then, as ``TIGRID_PIN_THREADS`` says (see the module's
    docstring), pin its CPU worker threads one per core (a few hundredths of a second,
    once; nothing is pinned where that fails: it only makes kernels faster)."""
    global _active, _pinned
    if _active is not None:
        return
    wanted = _resolve()
    keep_freed_memory()
    import taichi as ti

    pin = _pin_wanted(wanted["threads"])
    if pin:
        from tigrid import _affinity

        older = _affinity.threads_now()  # none of them can be one of Taichi's workers

    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(
            arch=getattr(ti, wanted["arch"]),
            cpu_max_num_threads=wanted["threads"],
            default_fp=ti.f64,
            default_ip=ti.i32,
            offline_cache=True,
            # Taichi's own fallback warnings are several lines on stderr; tigrid says it in
            # one (fallback_warning) and records the backend that ran.
            log_level=ti.ERROR,
        )
    actual = ti.lang.impl.current_cfg().arch
    wanted["backend"] = str(actual).rsplit(".", 1)[-1]
    _active = wanted
    if pin and wanted["backend"] in _CPU_BACKENDS:
        try:
            _pinned = _affinity.pin_workers(wanted["threads"], older)
        except Exception as exc:  # an optimisation only: never a reason not to run
            log.debug("Taichi's worker threads not pinned: %s", exc)


def initialized() -> bool:
    return _active is not None


def settings() -> dict:
    """The settings in use: ``arch`` (what ran: cpu, cuda, ...), ``threads``, ``backend``
    (what Taichi picked, e.g. ``x64`` or ``cuda``) and, when Taichi fell back to another
    backend, ``requested_arch``. Before initialisation, what would be used."""
    if _active is not None:
        out = dict(_active)
        asked, ran = out["arch"], _CPU_BACKENDS.get(out["backend"], out["backend"])
        if ran != asked and not (asked == "gpu" and ran != "cpu"):
            out["requested_arch"] = asked
        out["arch"] = ran
        return out
    out = _resolve()
    out["backend"] = None
    return out


def fallback_warning() -> str | None:
    """One line saying that the requested backend was not available, or None."""
    if _active is None:
        return None
    active = settings()
    if "requested_arch" not in active:
        return None
    return (f"arch {active['requested_arch']!r} is not available on this machine; "
            f"ran on {active['arch']} ({active['backend']})")


def is_cpu() -> bool:
    """Whether kernels run on the host CPU (Taichi backends x64 / arm64)."""
    ensure_init()
    return _active["backend"] in _CPU_BACKENDS


def pinned() -> tuple[int, ...]:
    """The CPUs that Taichi's CPU worker threads were pinned to, one per worker, in order;
    ``()`` when they were not (see :func:`ensure_init`)."""
    return _pinned


def _pin_mode() -> str:
    """``TIGRID_PIN_THREADS``: ``auto`` (also when unset), ``1`` or ``0``."""
    value = os.environ.get("TIGRID_PIN_THREADS", "").strip().lower() or "auto"
    if value not in ("auto", "0", "1"):
        raise ValueError(f"TIGRID_PIN_THREADS: must be 0, 1 or auto, got {value!r}")
    return value


def _pin_wanted(threads: int) -> bool:
    """Whether to pin ``threads`` CPU workers: ``TIGRID_PIN_THREADS=1`` whenever there are
    CPUs for them (the first ones of the process's affinity set, as ``taskset`` gives
    it: two such processes take the same ones), ``auto`` when they are as many as the
    CPUs this process may use (it then uses all of them, one worker each), ``0`` never;
    on Linux only."""
    mode = _pin_mode()
    cores = available_cores()
    if mode == "0" or threads < 2 or threads > cores or not hasattr(os, "sched_setaffinity"):
        return False
    return mode == "1" or threads == cores
