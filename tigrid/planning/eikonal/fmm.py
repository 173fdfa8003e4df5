"""Serial fast marching (Sect. 4.1), compiled: one serialized Taichi kernel.

Cells are Alive (final), NarrowBand (tentative, in the heap) or FarAway. The sources
start Alive at 0 and their 8 neighbours in the NarrowBand at distance / speed (the
shared seeds). Then, smallest T first: pop the NarrowBand cell with the smallest T,
make it Alive, and recompute each non-Alive neighbour by Eq. 7 (the shared
:func:`godunov_update`, keeping ``min(old, new)``). The NarrowBand is an array-backed
binary min-heap keyed by T, with each cell's heap position stored for decrease-key.
"""

import numpy as np
import taichi as ti

from tigrid.planning.eikonal._common import INF, GridSolver, Problem, godunov_update

FAR_AWAY, NARROW_BAND, ALIVE = 0, 1, 2


@ti.data_oriented
class FMMSolver(GridSolver):
    """Fields and the marching kernel for grids of up to ``capacity`` padded cells (one
    instance per process, kept by the caller)."""

    def __init__(self, capacity: int):
        super().__init__(capacity)
        # Per padded cell c = i * W + j: its state and its slot in the heap; the heap
        # holds at most every unpadded cell.
        self.state = ti.field(ti.i8, shape=capacity)
        self.pos = ti.field(ti.i32, shape=capacity)
        self.heap_t = ti.field(ti.f64, shape=capacity)
        self.heap_c = ti.field(ti.i32, shape=capacity)
        self.pops = ti.field(ti.i32, shape=1)
        # The seeds of the problem loaded (rows, columns, which are sources): the march
        # starts from them.
        self._seeds: tuple[np.ndarray, ...] | None = None

    @ti.func
    def _sift_up(self, k, t, c):
        """Place (t, c) at heap slot k or above (k: a free slot or c's own slot)."""
        while k > 0:
            p = (k - 1) >> 1
            tp = self.heap_t[p]
            if tp <= t:
                break
            cp = self.heap_c[p]
            self.heap_t[k] = tp
            self.heap_c[k] = cp
            self.pos[cp] = k
            k = p
        self.heap_t[k] = t
        self.heap_c[k] = c
        self.pos[c] = k

    @ti.func
    def _sift_down(self, size, t, c):
        """Place (t, c) at the root or below, in a heap of ``size`` entries."""
        k = 0
        while True:
            child = 2 * k + 1
            if child >= size:
                break
            tc = self.heap_t[child]
            r = child + 1
            if r < size:
                tr = self.heap_t[r]
                if tr < tc:
                    child = r
                    tc = tr
            if tc >= t:
                break
            cc = self.heap_c[child]
            self.heap_t[k] = tc
            self.heap_c[k] = cc
            self.pos[cc] = k
            k = child
        self.heap_t[k] = t
        self.heap_c[k] = c
        self.pos[c] = k

    @ti.func
    def _reset_state(self, serial: ti.template()):
        n, W = self.dims[0], self.dims[1] + 2
        ti.loop_config(serialize=serial)
        for c in range((n + 2) * W):
            i = c // W
            j = c % W
            s = ti.i8(FAR_AWAY)
            if i == 0 or i == n + 1 or j == 0 or j == W - 1:
                s = ti.i8(ALIVE)  # the halo never enters the band
            self.state[c] = s

    @ti.kernel
    def _march(
        self,
        si: ti.types.ndarray(dtype=ti.i32, ndim=1),
        sj: ti.types.ndarray(dtype=ti.i32, ndim=1),
        src: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        ti.loop_config(serialize=True)
        for _ in range(1):
            W = self.dims[1] + 2
            hx, hy, s = self.consts[0], self.consts[1], self.consts[2]
            c1, c2 = self.consts[3], self.consts[4]
            size = 0
            for k in range(si.shape[0]):
                c = (si[k] + 1) * W + sj[k] + 1
                if src[k]:
                    self.state[c] = ti.i8(ALIVE)
                else:
                    self.state[c] = ti.i8(NARROW_BAND)
                    self._sift_up(size, self.T[c], c)
                    size += 1
            pops = 0
            while size > 0:
                c = self.heap_c[0]
                size -= 1
                if size > 0:
                    self._sift_down(size, self.heap_t[size], self.heap_c[size])
                self.state[c] = ti.i8(ALIVE)
                pops += 1
                for d in ti.static(range(4)):
                    di, dj = ti.static(((-1, 0), (1, 0), (0, -1), (0, 1))[d])
                    nc = c + di * W + dj
                    st = self.state[nc]
                    hn = self.h[nc]
                    if st != ALIVE and hn < INF:
                        a = ti.min(self.T[nc - W], self.T[nc + W])
                        b = ti.min(self.T[nc - 1], self.T[nc + 1])
                        t = godunov_update(a, b, hn, hx, hy, s, c1, c2)
                        if t < self.T[nc]:
                            self.T[nc] = t
                            if st == NARROW_BAND:
                                self._sift_up(self.pos[nc], t, nc)
                            else:
                                self.state[nc] = ti.i8(NARROW_BAND)
                                self._sift_up(size, t, nc)
                                size += 1
            self.pops[0] = pops

    def load(self, problem: Problem) -> None:
        """The shared load, and the seeds kept for the march."""
        super().load(problem)
        self._seeds = problem.seed_i, problem.seed_j, problem.seed_src

    def iterate(self) -> int:
        """March the problem loaded until the band is empty; returns the heap pops (once
        per load: the march leaves the heap empty)."""
        self.loaded()  # and with it its seeds
        self._march(*self._seeds)
        return int(self.pops[0])
