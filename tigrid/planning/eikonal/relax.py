"""Parallel relaxation: tiled Gauss-Seidel fast sweeping, run as a dataflow wavefront.

Every cell solves its own Eq. 7 from its neighbours' current values (the shared
:func:`godunov_update`) and keeps ``min(old, new)``. A *sweep* visits the cells in one
of the four diagonal orders (rows ascending or descending x columns ascending or
descending), Gauss-Seidel style, so information crosses the whole grid along that
quadrant in one sweep; the four orders alternate until a sweep changes no value.

Parallel schedule. The grid is cut into ``TILE x TILE`` tiles. In the sweep order a tile
depends only on its two upstream tiles (the previous one along each axis), so all tiles
of a tile-anti-diagonal are independent. On the CPU a sweep is ONE kernel launch (a
launch costs ~0.1 ms here, so one per anti-diagonal would cost more than the work): one
worker per thread takes *ready* blocks of ``GROUP x GROUP`` tiles (both upstream blocks
finished) from a shared queue, relaxes their tiles in sweep order, and releases each
downstream block whose last upstream block that was. A worker never holds a block it
cannot start, so a worker that the OS deschedules (a busy machine) stalls only what is
downstream of its block. Small grids (``MIN_PARALLEL_TILES``) run one worker in plain
wavefront order. Inside a tile the rows go four at a time, each a column behind the one
before: four independent updates per step for the CPU to overlap (one row alone is a
chain, latency bound on the square root), whose upstream values are the ones just
computed, kept in registers (see :meth:`RelaxSolver._relax_strip`).

Measured alternatives (2048^2, 2 cores): one launch per tile-anti-diagonal, ~10 ms of
launches per sweep; one launch per sweep with tiles handed out by Taichi's range-for,
serial (it gives each thread one contiguous half of the range); tiles claimed in a
fixed order with a spin-wait on their upstream tiles, 2-3x slower than one thread
whenever another process holds a core; row-major order inside a tile, 1.5-3x slower;
cell anti-diagonals inside a tile (independent too, but every cell loads its four
neighbours and itself), 1.3-1.5x slower on a full sweep, 1.2-1.6x on whole solves
(512^2 to 2048^2); a branch per changed cell testing the tile's four edges, 1.1-1.2x
slower than the two change masks; T and h interleaved in one array (half the pages a
tile touches), 1.1x slower at 4096^2; 64 x 64 tiles, 1.2x slower. One full sweep (every
tile relaxed, one thread) costs 6.4-8.6 ns per cell here at 512^2, 2048^2 and 4096^2
alike: compute, not memory (512^2 fits in the cache).

Determinism. Whatever the thread count or timing, when a cell is updated its upstream
neighbours hold this sweep's values and its downstream neighbours last sweep's: the
values are exactly those of the serial Gauss-Seidel sweep, bit for bit.

Work skipping. A tile is relaxed only if it is *dirty*: it changed when last relaxed,
or a neighbour changed a cell on their shared edge since. A clean tile is a fixed point
of the update, so skipping it changes nothing; the run stops after the first sweep in
which no relaxed tile changed (an exact test: no value changed).

Backends without safe spinning between threads (GPUs) launch the same tile code once
per tile-anti-diagonal instead: the same dependency order, hence the same values.
"""

import numpy as np
import taichi as ti

from tigrid import runtime
from tigrid.planning.eikonal._common import (
    GridSolver,
    Problem,
    godunov_update,
    root_constants,
    smaller,
)

TILE = 32  # at most 32: a tile's changed rows and columns are bits of a 32-bit mask
# The dataflow schedules blocks of GROUP x GROUP tiles (relaxed one tile after the other):
# its queue costs several atomics per block, on cache lines both workers touch. Measured
# at 2048^2 on 2 threads: GROUP 1 -> 106/88 ms (random/paper2), 2 -> 82/70, 4 -> 67/63.
GROUP = 4
# Taichi 1.7 gives each CPU thread one contiguous chunk of a range-for, of at least this
# many iterations; one worker sits at the start of each chunk.
CHUNK = 512
# Below this many tiles (about 1250 x 1250 cells) the parallel launch, the queue and the
# serial parts of a solve eat the gain (measured: none up to 1024 x 1024): one worker.
MIN_PARALLEL_TILES = 1500
# Rows of a tile relaxed side by side (see RelaxSolver._relax_strip). Measured at 2048^2,
# one thread, whole solves against cell anti-diagonals: 2 rows 1.1-1.3x, 4 rows 1.4-1.6x,
# 8 rows 1.2-1.6x faster.
STRIP = 4
# Sweep directions (row step, column step), cycled.
DIRECTIONS = ((1, 1), (-1, 1), (-1, -1), (1, -1))


@ti.data_oriented
class RelaxSolver(GridSolver):
    """Fields and kernels for one grid shape (cached by the caller)."""

    def __init__(self, shape: tuple[int, int], tile: int = TILE, group: int = GROUP):
        super().__init__(shape)
        if not 1 <= tile <= 32:
            raise ValueError(f"tile must be between 1 and 32 cells, got {tile}")
        self.tile = tile
        self.group = group
        self.nI = -(-self.n // tile)
        self.nJ = -(-self.m // tile)
        self.n_tiles = self.nI * self.nJ
        self.nU = -(-self.nI // group)  # blocks of group x group tiles
        self.nV = -(-self.nJ // group)
        self.n_blocks = self.nU * self.nV
        tiles = (self.nI, self.nJ)
        self.dirty = ti.field(ti.i32, shape=tiles)
        # upstream blocks finished this sweep
        self.pending = ti.field(ti.i32, shape=(self.nU, self.nV))
        # The ready queue: slot k holds the k-th block to become ready (sweep coordinates
        # packed as U' * nV + V'); a slot is valid / claimed when its epoch is this sweep's.
        self.ready = ti.field(ti.i32, shape=self.n_blocks)
        self.ready_epoch = ti.field(ti.i32, shape=self.n_blocks)
        self.claim_epoch = ti.field(ti.i32, shape=self.n_blocks)
        self.head = ti.field(ti.i32, shape=())
        self.tail = ti.field(ti.i32, shape=())
        self.exited = ti.field(ti.i32, shape=())
        self.changed = ti.field(ti.i32, shape=())  # tiles that changed, summed over sweeps
        self.tail[None] = 1  # slot 0 is always the sweep's first block
        order, starts = self._wavefront_order(self.nI, self.nJ)
        self.diag_starts = starts
        self.order = ti.field(ti.i32, shape=self.n_tiles)
        self.order.from_numpy(order[:, 0] * self.nJ + order[:, 1])
        self.epoch = 0  # sweeps ever run on this instance: the slot epochs never reset

    @staticmethod
    def _wavefront_order(nI: int, nJ: int):
        """Tiles (sweep coordinates) by anti-diagonal, and where each diagonal starts."""
        order, starts = [], [0]
        for k in range(nI + nJ - 1):
            for i in range(max(0, k - nJ + 1), min(k, nI - 1) + 1):
                order.append((i, k - i))
            starts.append(len(order))
        return np.array(order, dtype=np.int32), starts

    # -- one tile ----------------------------------------------------------------------------

    @ti.func
    def _relax_tile(self, I, J, si, sj, hx, hy, s, c1, c2):
        """Gauss-Seidel over tile (I, J) in the sweep order; returns change flags:
        1 any change, 2/4 its low/high row edge changed, 8/16 its low/high column edge.

        The rows go in strips of ``STRIP`` (:meth:`_relax_strip`), the last few one by
        one. A change sets the bit of its row and of its column (in sweep order) in two
        masks that give the edge flags at the end (measured at 2048^2, one full sweep:
        1.1-1.2x faster than a branch per cell testing the four edges).
        """
        B = ti.static(self.tile)
        i_lo = 1 + I * B
        j_lo = 1 + J * B
        bi = ti.min(B, self.n - I * B)
        bj = ti.min(B, self.m - J * B)
        i0 = ti.select(si > 0, i_lo, i_lo + bi - 1)
        j0 = ti.select(sj > 0, j_lo, j_lo + bj - 1)
        rows = ti.u32(0)  # bit k: row i0 + si k changed
        cols = ti.u32(0)  # bit l: column j0 + sj l changed
        strips = bi // STRIP
        for k in range(strips):
            r, c = self._relax_strip(STRIP, k * STRIP, i0, j0, bj, si, sj, hx, hy, s, c1, c2)
            rows |= r
            cols |= c
        for k in range(strips * STRIP, bi):
            r, c = self._relax_strip(1, k, i0, j0, bj, si, sj, hx, hy, s, c1, c2)
            rows |= r
            cols |= c
        first_i, last_i = rows & 1, (rows >> ti.u32(bi - 1)) & 1
        first_j, last_j = cols & 1, (cols >> ti.u32(bj - 1)) & 1
        flags = ti.u32(rows != 0)
        flags |= ti.select(si > 0, first_i, last_i) << 1 | ti.select(si > 0, last_i, first_i) << 2
        flags |= ti.select(sj > 0, first_j, last_j) << 3 | ti.select(sj > 0, last_j, first_j) << 4
        return ti.i32(flags)

    @ti.func
    def _relax_strip(self, rows_: ti.template(), k0, i0, j0, bj, si, sj, hx, hy, s, c1, c2):
        """Rows ``k0 .. k0 + rows_ - 1`` of a tile (sweep order, ``bj`` columns), each row
        one column behind the row before it: step ``t`` updates cell ``(k0 + r, t - r)`` of
        every row ``r``. Returns the changed-row and changed-column masks.

        The cells of one step are independent (their upstream cells were updated in
        earlier steps), and each cell's upstream values are the new values just computed,
        its row's and the row before's, kept in registers; its old value and the one
        below it were loaded a step before, as the row's and the next row's right-hand
        neighbour. A cell loads its right-hand neighbour and its slowness (the strip's
        first row also the value above, its last the value below), instead of all four
        neighbours and its own value.
        """
        left = ti.Vector([0.0] * rows_, dt=ti.f64)  # row r: the new value left of its next cell
        here = ti.Vector([0.0] * rows_, dt=ti.f64)  # row r: the old value of its next cell
        for r in ti.static(range(rows_)):
            left[r] = self.T[i0 + si * (k0 + r), j0 - sj]
            here[r] = self.T[i0 + si * (k0 + r), j0]
        rows = ti.u32(0)
        cols = ti.u32(0)
        for t in range(bj + rows_ - 1):
            # Last row first: a row reads the row below's right-hand value of this step
            # and the row above's new value of the previous step.
            for q in ti.static(range(rows_)):
                r = ti.static(rows_ - 1 - q)
                l = t - r
                if 0 <= l < bj:  # the strip's ragged ends
                    i = i0 + si * (k0 + r)
                    j = j0 + sj * l
                    up = left[0]  # (its type; overwritten)
                    if ti.static(r == 0):
                        up = self.T[i - si, j]
                    else:
                        up = left[r - 1]
                    down = here[0]
                    if ti.static(r == rows_ - 1):
                        down = self.T[i + si, j]
                    else:
                        down = here[r + 1]
                    right = self.T[i, j + sj]
                    t_new = godunov_update(smaller(up, down), smaller(left[r], right),
                                           self.h[i, j], hx, hy, s, c1, c2)
                    changed = ti.u32(t_new < here[r])
                    left[r] = smaller(t_new, here[r])
                    self.T[i, j] = left[r]
                    here[r] = right
                    rows |= changed << ti.u32(k0 + r)
                    cols |= changed << ti.u32(l)
        return rows, cols

    @ti.func
    def _physical(self, Ip, Jp, si, sj):
        return ti.select(si > 0, Ip, self.nI - 1 - Ip), ti.select(sj > 0, Jp, self.nJ - 1 - Jp)

    @ti.func
    def _visit(self, Ip, Jp, si, sj, hx, hy, s, c1, c2):
        """Relax tile (I', J') (sweep coordinates) if dirty and mark the neighbours whose
        shared edge changed. Only this tile's own flag and the flags of tiles that are
        either finished or waiting on this one are touched: no race on a flag."""
        I, J = self._physical(Ip, Jp, si, sj)
        if self.dirty[I, J]:
            flags = self._relax_tile(I, J, si, sj, hx, hy, s, c1, c2)
            self.dirty[I, J] = flags & 1
            if flags & 1:
                ti.atomic_add(self.changed[None], 1)
            if flags & 2 and I > 0:
                self.dirty[I - 1, J] = 1
            if flags & 4 and I < self.nI - 1:
                self.dirty[I + 1, J] = 1
            if flags & 8 and J > 0:
                self.dirty[I, J - 1] = 1
            if flags & 16 and J < self.nJ - 1:
                self.dirty[I, J + 1] = 1

    # -- sweeps ------------------------------------------------------------------------------

    @ti.func
    def _release(self, Up, Vp, si, sj, epoch):
        """One upstream block of (U', V') finished; queue it when it was the last one."""
        U = ti.select(si > 0, Up, self.nU - 1 - Up)
        V = ti.select(sj > 0, Vp, self.nV - 1 - Vp)
        need = ti.i32(Up > 0) + ti.i32(Vp > 0)
        if ti.atomic_add(self.pending[U, V], 1) + 1 == need:
            slot = ti.atomic_add(self.tail[None], 1)
            self.ready[slot] = Up * self.nV + Vp
            ti.atomic_max(self.ready_epoch[slot], epoch)  # publishes the slot (seq_cst)

    @ti.func
    def _visit_block(self, Up, Vp, si, sj, hx, hy, s, c1, c2):
        """The tiles of block (U', V') in sweep order (each after its upstream tiles)."""
        G = ti.static(self.group)
        for a in range(G):
            Ip = Up * G + a
            if Ip < self.nI:
                for b in range(G):
                    Jp = Vp * G + b
                    if Jp < self.nJ:
                        self._visit(Ip, Jp, si, sj, hx, hy, s, c1, c2)

    @ti.kernel
    def _sweep_dataflow(self, workers: ti.i32, epoch: ti.i32, si: ti.i32, sj: ti.i32,
                        hx: ti.f64, hy: ti.f64, s: ti.f64, c1: ti.f64, c2: ti.f64) -> ti.i32:
        for w in range(workers * CHUNK):
            if w % CHUNK == 0:  # a worker (see CHUNK); the other iterations are empty
                while True:
                    k = ti.atomic_or(self.head[None], 0)
                    if k >= self.n_blocks:
                        break
                    # Slot 0 is the sweep's first block; others once published. Claim a
                    # slot with a test-and-set, so no worker ever owns an empty slot.
                    if k == 0 or ti.atomic_or(self.ready_epoch[k], 0) == epoch:
                        if ti.atomic_max(self.claim_epoch[k], epoch) < epoch:
                            ti.atomic_add(self.head[None], 1)
                            q = ti.select(k == 0, 0, self.ready[k])
                            Up = q // self.nV
                            Vp = q % self.nV
                            U = ti.select(si > 0, Up, self.nU - 1 - Up)
                            V = ti.select(sj > 0, Vp, self.nV - 1 - Vp)
                            self.pending[U, V] = 0  # complete for this sweep: reset for the next
                            self._visit_block(Up, Vp, si, sj, hx, hy, s, c1, c2)
                            if Up + 1 < self.nU:
                                self._release(Up + 1, Vp, si, sj, epoch)
                            if Vp + 1 < self.nV:
                                self._release(Up, Vp + 1, si, sj, epoch)
                if ti.atomic_add(self.exited[None], 1) == workers - 1:
                    self.head[None] = 0  # the last worker out: nobody reads these any more
                    self.tail[None] = 1
                    self.exited[None] = 0
        return self.changed[None]  # saves a launch to read it

    @ti.kernel
    def _sweep_diagonal(self, q0: ti.i32, q1: ti.i32, si: ti.i32, sj: ti.i32,
                        hx: ti.f64, hy: ti.f64, s: ti.f64, c1: ti.f64, c2: ti.f64):
        for q in range(q0, q1):
            p = self.order[q]
            self._visit(p // self.nJ, p % self.nJ, si, sj, hx, hy, s, c1, c2)

    @ti.kernel
    def _sweep_serial(self, si: ti.i32, sj: ti.i32, hx: ti.f64, hy: ti.f64, s: ti.f64,
                      c1: ti.f64, c2: ti.f64) -> ti.i32:
        ti.loop_config(serialize=True)
        for q in range(self.n_tiles):
            p = self.order[q]
            self._visit(p // self.nJ, p % self.nJ, si, sj, hx, hy, s, c1, c2)
        return self.changed[None]

    @ti.func
    def _reset_state(self):
        ti.loop_config(serialize=True)  # a few thousand flags
        for t in range(self.n_tiles):
            self.dirty[t // self.nJ, t % self.nJ] = 0
        self.changed[None] = 0

    @ti.func
    def _seeded(self, i, j):
        # A seed on a tile's edge must wake the tile across that edge as well: its first
        # relaxation would otherwise never see a change there (no relaxed cell changed).
        for di, dj in ti.static(ti.ndrange((-1, 2), (-1, 2))):
            I = (i + di) // self.tile
            J = (j + dj) // self.tile
            if 0 <= i + di < self.n and 0 <= j + dj < self.m:
                self.dirty[I, J] = 1

    def solve(self, problem: Problem, *, dataflow: bool | None = None,
              max_sweeps: int | None = None) -> int:
        """Relax to the fixed point; returns the number of sweeps (the last changed nothing).

        ``dataflow``: one launch per sweep with the ready queue (default on the CPU), or
        one launch per tile-anti-diagonal (default elsewhere). Same values either way.
        """
        if dataflow is None:
            dataflow = runtime.is_cpu()
        workers = runtime.settings()["threads"] if self.n_tiles >= MIN_PARALLEL_TILES else 1
        if max_sweeps is None:
            max_sweeps = 4 * (self.n + self.m) + 8  # far beyond any real case: a guard
        self.load(problem)  # also clears dirty and changed (_reset_state)
        args = (problem.hx, problem.hy, *root_constants(problem.hx, problem.hy))
        before = 0
        sweeps = 0
        while True:
            si, sj = DIRECTIONS[sweeps % 4]
            if dataflow and workers == 1:  # in wavefront order: no queue needed
                now = self._sweep_serial(si, sj, *args)
            elif dataflow:
                self.epoch += 1
                now = self._sweep_dataflow(workers, self.epoch, si, sj, *args)
            else:
                s = self.diag_starts
                for k in range(len(s) - 1):
                    self._sweep_diagonal(s[k], s[k + 1], si, sj, *args)
                now = self.changed[None]
            sweeps += 1
            if now == before:
                return sweeps
            before = now
            if sweeps >= max_sweeps:
                raise RuntimeError(f"relaxation did not converge in {max_sweeps} sweeps")
