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

import taichi as ti

from tigrid import runtime
from tigrid.planning.eikonal._common import (
    GridSolver,
    godunov_update,
    smaller,
)

TILE = 32  # at most 32: a tile's changed rows and columns are bits of a 32-bit mask
# The dataflow schedules blocks of GROUP x GROUP tiles (relaxed one tile after the other):
# its queue costs several atomics per block, on cache lines both workers touch. Measured
# at 2048^2 on 2 threads: GROUP 1 -> 106/88 ms (random/paper2), 2 -> 82/70, 4 -> 67/63.
GROUP = 4
# One worker sits at the start of each chunk of a range-for that a CPU thread is given.
CHUNK = runtime.CPU_CHUNK
# Below this many tiles (about 1250 x 1250 cells) the parallel launch, the queue and the
# serial parts of a solve eat the gain (measured: none up to 1024 x 1024): one worker.
MIN_PARALLEL_TILES = 1500
# Rows of a tile relaxed side by side (see RelaxSolver._relax_strip). Measured at 2048^2,
# one thread, whole solves against cell anti-diagonals: 2 rows 1.1-1.3x, 4 rows 1.4-1.6x,
# 8 rows 1.2-1.6x faster.
STRIP = 4
# Sweep directions (row step, column step), cycled.
DIRECTIONS = ((1, 1), (-1, 1), (-1, -1), (1, -1))
# The dataflow's counters, a cache line (16 int32) apart in one field.
HEAD, TAIL, EXITED, CHANGED = 0, 16, 32, 48


def tiles(shape: tuple[int, int], tile: int = TILE) -> tuple[int, int]:
    """Tiles of ``tile x tile`` cells along each axis of a grid of ``shape``."""
    return -(-shape[0] // tile), -(-shape[1] // tile)


def most_tiles(capacity: int, tile: int) -> int:
    """The most tiles of any grid whose padded grid has at most ``capacity`` cells: with
    ``(n + 2)(m + 2) <= C``, ``ceil(n / B) ceil(m / B) <= nm / B^2 + (n + m) / B + 1`` and
    ``nm <= C``, ``n + m <= C / 2``."""
    return capacity // (tile * tile) + capacity // (2 * tile) + 2


@ti.data_oriented
class RelaxSolver(GridSolver):
    """Fields and kernels for grids of up to ``capacity`` padded cells, of any shape (one
    instance per process and tile size, kept by the caller)."""

    def __init__(self, capacity: int, tile: int = TILE, group: int = GROUP):
        if not 1 <= tile <= 32:
            raise ValueError(f"tile must be between 1 and 32 cells, got {tile}")
        self.tile = tile
        self.group = group
        self.epoch = 0  # sweeps ever run on this instance: the slot epochs never reset
        super().__init__(capacity)
        most = most_tiles(capacity, tile)  # and at least as many blocks
        # Per tile I * nJ + J: relax it this sweep.
        self.dirty = ti.field(ti.i32, shape=most)
        # Per block U * nV + V: its upstream blocks finished this sweep.
        self.pending = ti.field(ti.i32, shape=most)
        # The ready queue: slot k holds the k-th block to become ready (sweep coordinates
        # packed as U' * nV + V'); a slot is valid / claimed when its epoch is this sweep's.
        self.ready = ti.field(ti.i32, shape=most)
        self.ready_epoch = ti.field(ti.i32, shape=most)
        self.claim_epoch = ti.field(ti.i32, shape=most)
        self.counters = ti.field(ti.i32, shape=CHANGED + 16)  # CHANGED: summed over sweeps
        self.counters[TAIL] = 1  # slot 0 is always the sweep's first block

    def queued(self, shape: tuple[int, int]) -> bool:
        """Whether a grid of ``shape`` has the tiles for all threads (the ready queue) or
        for one worker (``MIN_PARALLEL_TILES``)."""
        nI, nJ = tiles(shape, self.tile)
        return nI * nJ >= MIN_PARALLEL_TILES

    def variant(self, shape: tuple[int, int]):
        # (Not the diagonal sweeps of solve(dataflow=False), which only GPUs run unasked.)
        return self.serial(shape), self.queued(shape)

    # -- the grid loaded ---------------------------------------------------------------------

    @ti.func
    def _grid(self):
        """(n, m, nI, nJ, nU, nV) of the grid loaded: cells, tiles and blocks per axis."""
        B = ti.static(self.tile)
        G = ti.static(self.group)
        n, m = self.dims[0], self.dims[1]
        nI = (n + B - 1) // B
        nJ = (m + B - 1) // B
        return ti.Vector([n, m, nI, nJ, (nI + G - 1) // G, (nJ + G - 1) // G])

    @ti.func
    def _spacing(self):
        """(hx, hy, s, c1, c2) of the grid loaded (see root_constants)."""
        return ti.Vector([self.consts[k] for k in ti.static(range(5))], dt=ti.f64)

    # -- one tile ----------------------------------------------------------------------------

    @ti.func
    def _relax_tile(self, I, J, si, sj, g, c):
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
        bi = ti.min(B, g[0] - I * B)
        bj = ti.min(B, g[1] - J * B)
        i0 = ti.select(si > 0, i_lo, i_lo + bi - 1)
        j0 = ti.select(sj > 0, j_lo, j_lo + bj - 1)
        W = g[1] + 2
        rows = ti.u32(0)  # bit k: row i0 + si k changed
        cols = ti.u32(0)  # bit l: column j0 + sj l changed
        strips = bi // STRIP
        for k in range(strips):
            r, q = self._relax_strip(STRIP, k * STRIP, i0, j0, bj, W, si, sj, c)
            rows |= r
            cols |= q
        for k in range(strips * STRIP, bi):
            r, q = self._relax_strip(1, k, i0, j0, bj, W, si, sj, c)
            rows |= r
            cols |= q
        first_i, last_i = rows & 1, (rows >> ti.u32(bi - 1)) & 1
        first_j, last_j = cols & 1, (cols >> ti.u32(bj - 1)) & 1
        flags = ti.u32(rows != 0)
        flags |= ti.select(si > 0, first_i, last_i) << 1 | ti.select(si > 0, last_i, first_i) << 2
        flags |= ti.select(sj > 0, first_j, last_j) << 3 | ti.select(sj > 0, last_j, first_j) << 4
        return ti.i32(flags)

    @ti.func
    def _relax_strip(self, rows_: ti.template(), k0, i0, j0, bj, W, si, sj, c):
        """Rows ``k0 .. k0 + rows_ - 1`` of a tile (sweep order, ``bj`` columns, rows ``W``
        cells apart), each row one column behind the row before it: step ``t`` updates
        cell ``(k0 + r, t - r)`` of every row ``r``. Returns the changed-row and
        changed-column masks. ``c``: the spacing's constants (:meth:`_spacing`).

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
        di = si * W  # the next row in sweep order, in the flat fields
        for r in ti.static(range(rows_)):
            left[r] = self.T[(i0 + si * (k0 + r)) * W + j0 - sj]
            here[r] = self.T[(i0 + si * (k0 + r)) * W + j0]
        rows = ti.u32(0)
        cols = ti.u32(0)
        for t in range(bj + rows_ - 1):
            # Last row first: a row reads the row below's right-hand value of this step
            # and the row above's new value of the previous step.
            for q in ti.static(range(rows_)):
                r = ti.static(rows_ - 1 - q)
                l = t - r
                if 0 <= l < bj:  # the strip's ragged ends
                    at = (i0 + si * (k0 + r)) * W + j0 + sj * l
                    up = left[0]  # (its type; overwritten)
                    if ti.static(r == 0):
                        up = self.T[at - di]
                    else:
                        up = left[r - 1]
                    down = here[0]
                    if ti.static(r == rows_ - 1):
                        down = self.T[at + di]
                    else:
                        down = here[r + 1]
                    right = self.T[at + sj]
                    t_new = godunov_update(smaller(up, down), smaller(left[r], right),
                                           self.h[at], c[0], c[1], c[2], c[3], c[4])
                    changed = ti.u32(t_new < here[r])
                    left[r] = smaller(t_new, here[r])
                    self.T[at] = left[r]
                    here[r] = right
                    rows |= changed << ti.u32(k0 + r)
                    cols |= changed << ti.u32(l)
        return rows, cols

    @ti.func
    def _physical(self, Ip, Jp, si, sj, g):
        return ti.select(si > 0, Ip, g[2] - 1 - Ip), ti.select(sj > 0, Jp, g[3] - 1 - Jp)

    @ti.func
    def _visit(self, Ip, Jp, si, sj, g, c):
        """Relax tile (I', J') (sweep coordinates) if dirty and mark the neighbours whose
        shared edge changed. Only this tile's own flag and the flags of tiles that are
        either finished or waiting on this one are touched: no race on a flag."""
        I, J = self._physical(Ip, Jp, si, sj, g)
        nI, nJ = g[2], g[3]
        k = I * nJ + J
        if self.dirty[k]:
            flags = self._relax_tile(I, J, si, sj, g, c)
            self.dirty[k] = flags & 1
            if flags & 1:
                ti.atomic_add(self.counters[CHANGED], 1)
            if flags & 2 and I > 0:
                self.dirty[k - nJ] = 1
            if flags & 4 and I < nI - 1:
                self.dirty[k + nJ] = 1
            if flags & 8 and J > 0:
                self.dirty[k - 1] = 1
            if flags & 16 and J < nJ - 1:
                self.dirty[k + 1] = 1

    # -- sweeps ------------------------------------------------------------------------------

    @ti.func
    def _release(self, Up, Vp, si, sj, epoch, g):
        """One upstream block of (U', V') finished; queue it when it was the last one."""
        nU, nV = g[4], g[5]
        U = ti.select(si > 0, Up, nU - 1 - Up)
        V = ti.select(sj > 0, Vp, nV - 1 - Vp)
        need = ti.i32(Up > 0) + ti.i32(Vp > 0)
        if ti.atomic_add(self.pending[U * nV + V], 1) + 1 == need:
            slot = ti.atomic_add(self.counters[TAIL], 1)
            self.ready[slot] = Up * nV + Vp
            ti.atomic_max(self.ready_epoch[slot], epoch)  # publishes the slot (seq_cst)

    @ti.func
    def _visit_block(self, Up, Vp, si, sj, g, c):
        """The tiles of block (U', V') in sweep order (each after its upstream tiles)."""
        G = ti.static(self.group)
        for a in range(G):
            Ip = Up * G + a
            if Ip < g[2]:
                for b in range(G):
                    Jp = Vp * G + b
                    if Jp < g[3]:
                        self._visit(Ip, Jp, si, sj, g, c)

    @ti.kernel
    def _sweep_dataflow(self, workers: ti.i32, epoch: ti.i32, si: ti.i32, sj: ti.i32) -> ti.i32:
        for w in range(workers * CHUNK):
            if w % CHUNK == 0:  # a worker (see CHUNK); the other iterations are empty
                g = self._grid()
                c = self._spacing()
                nU, nV = g[4], g[5]
                while True:
                    k = ti.atomic_or(self.counters[HEAD], 0)
                    if k >= nU * nV:
                        break
                    # Slot 0 is the sweep's first block; others once published. Claim a
                    # slot with a test-and-set, so no worker ever owns an empty slot.
                    if k == 0 or ti.atomic_or(self.ready_epoch[k], 0) == epoch:
                        if ti.atomic_max(self.claim_epoch[k], epoch) < epoch:
                            ti.atomic_add(self.counters[HEAD], 1)
                            q = ti.select(k == 0, 0, self.ready[k])
                            Up = q // nV
                            Vp = q % nV
                            U = ti.select(si > 0, Up, nU - 1 - Up)
                            V = ti.select(sj > 0, Vp, nV - 1 - Vp)
                            self.pending[U * nV + V] = 0  # complete this sweep: reset for the next
                            self._visit_block(Up, Vp, si, sj, g, c)
                            if Up + 1 < nU:
                                self._release(Up + 1, Vp, si, sj, epoch, g)
                            if Vp + 1 < nV:
                                self._release(Up, Vp + 1, si, sj, epoch, g)
                if ti.atomic_add(self.counters[EXITED], 1) == workers - 1:
                    self.counters[HEAD] = 0  # the last worker out: nobody reads these any more
                    self.counters[TAIL] = 1
                    self.counters[EXITED] = 0
        return self.counters[CHANGED]  # saves a launch to read it

    @ti.kernel
    def _sweep_diagonal(self, k: ti.i32, lo: ti.i32, hi: ti.i32, si: ti.i32, sj: ti.i32):
        for Ip in range(lo, hi):  # the tiles (I', k - I') of tile-anti-diagonal k
            self._visit(Ip, k - Ip, si, sj, self._grid(), self._spacing())

    @ti.kernel
    def _sweep_serial(self, si: ti.i32, sj: ti.i32) -> ti.i32:
        ti.loop_config(serialize=True)
        for _ in range(1):
            g = self._grid()
            c = self._spacing()
            nI, nJ = g[2], g[3]
            for k in range(nI + nJ - 1):  # tile-anti-diagonals, in wavefront order
                for Ip in range(ti.max(0, k - nJ + 1), ti.min(k, nI - 1) + 1):
                    self._visit(Ip, k - Ip, si, sj, g, c)
        return self.counters[CHANGED]

    @ti.func
    def _reset_state(self, serial: ti.template()):
        ti.loop_config(serialize=True)  # a few thousand flags
        for _ in range(1):
            g = self._grid()
            for t in range(g[2] * g[3]):
                self.dirty[t] = 0
            self.counters[CHANGED] = 0

    @ti.func
    def _seeded(self, i, j):
        # A seed on a tile's edge must wake the tile across that edge as well: its first
        # relaxation would otherwise never see a change there (no relaxed cell changed).
        g = self._grid()
        for di, dj in ti.static(ti.ndrange((-1, 2), (-1, 2))):
            if 0 <= i + di < g[0] and 0 <= j + dj < g[1]:
                self.dirty[(i + di) // self.tile * g[3] + (j + dj) // self.tile] = 1

    def iterate(self, *, dataflow: bool | None = None, max_sweeps: int | None = None) -> int:
        """Relax the problem loaded to the fixed point; returns the number of sweeps (the
        last changed nothing). Once per load, which clears the change counts it reads.

        ``dataflow``: one launch per sweep with the ready queue (default on the CPU), or
        one launch per tile-anti-diagonal (default elsewhere). Same values either way.
        """
        shape = self.loaded()
        if dataflow is None:
            dataflow = runtime.is_cpu()
        n, m = shape
        nI, nJ = tiles(shape, self.tile)
        workers = runtime.settings()["threads"] if self.queued(shape) else 1
        if max_sweeps is None:
            max_sweeps = 4 * (n + m) + 8  # far beyond any real case: a guard
        before = 0  # the load cleared dirty and changed (_reset_state)
        sweeps = 0
        while True:
            si, sj = DIRECTIONS[sweeps % 4]
            if dataflow and workers == 1:  # in wavefront order: no queue needed
                now = self._sweep_serial(si, sj)
            elif dataflow:
                self.epoch += 1
                now = self._sweep_dataflow(workers, self.epoch, si, sj)
            else:
                for k in range(nI + nJ - 1):
                    self._sweep_diagonal(k, max(0, k - nJ + 1), min(k, nI - 1) + 1, si, sj)
                now = self.counters[CHANGED]
            sweeps += 1
            if now == before:
                return sweeps
            before = now
            if sweeps >= max_sweeps:
                raise RuntimeError(f"relaxation did not converge in {max_sweeps} sweeps")
