"""FastSLAM's particle set: poses, weights and the landmark maps in copy-on-write blocks.

:class:`ParticleSet` holds ``M`` particles as arrays (no per-particle objects). Landmark storage
is block-shared with copy-on-write, a flat version of Montemerlo's landmark tree: slots come in
blocks of :data:`BLOCK`, a table names each particle's blocks in a pool, and a resampling copies
the table, not the landmarks. The helpers below move rows of the pool (:func:`_set_rows`), find
distinct values without ``np.unique`` (:func:`_distinct`) and order new landmarks along a
Z-order curve (:func:`_morton_order`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray, IntArray
from mrslam.slam._linalg import POSE_RESET_VAR, Sym3
from mrslam.slam.resampling import normalise_log_weights

#: landmark slots per storage block (the unit of sharing between particles)
BLOCK = 8
#: pools smaller than this (in blocks) are never compacted
_COMPACT_MIN_BLOCKS = 4096


def _set_rows(dst: NDArray[Any], index: NDArray[np.integer], values: ArrayLike) -> None:
    """``dst[index] = values`` along the first axis of a C-contiguous ``dst``, each row moved as
    one opaque item (NumPy's fancy assignment of multi-element rows is several times slower
    than of single items)."""
    if dst.ndim == 1:
        dst[index] = values
        return
    index = np.asarray(index).ravel()
    shape = (index.size,) + dst.shape[1:]
    if not (isinstance(values, np.ndarray) and values.dtype == dst.dtype
            and values.flags.c_contiguous and values.size == index.size * dst[0].size):
        values = np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=dst.dtype),
                                                      shape))
    item = np.dtype((np.void, dst.strides[0]))
    dst.reshape(dst.shape[0], -1).view(item)[:, 0][index] = values.reshape(
        index.size, -1).view(item)[:, 0]


def _distinct(a: NDArray[np.integer]) -> IntArray:
    """Sorted distinct values of ``a`` (``np.unique`` without its import of ``numpy.ma`` on
    first use, which would land in a filter step)."""
    s = np.sort(np.asarray(a, dtype=np.int64).ravel())
    keep = np.empty(s.size, bool)
    keep[:1] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def _morton_order(x: FloatArray, y: FloatArray) -> IntArray:
    """The order of points ``(x, y)`` along a Z-order (Morton) curve over their bounding box
    (16 bits per axis): points near each other come near each other."""
    def spread(v: FloatArray) -> NDArray[np.uint64]:
        lo, hi = float(v.min()), float(v.max())
        q = ((v - lo) * (65535.0 / (hi - lo)) if hi > lo else np.zeros_like(v)).astype(np.uint64)
        for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)):
            q = (q | (q << np.uint64(shift))) & np.uint64(mask)
        return q

    return np.argsort(spread(x) | (spread(y) << np.uint64(1)), kind="stable")


def _column_major(table: IntArray) -> IntArray:
    """The block table in its storage order (column-major, int64)."""
    return np.asfortranarray(table, dtype=np.int64)


def _blank_block() -> dict[str, NDArray[Any]]:
    """The content of an empty block: what an unused landmark slot holds."""
    return {"mean": np.zeros((BLOCK, 2)), "cov": np.tile(np.eye(2), (BLOCK, 1, 1)),
            "sig": np.zeros((BLOCK, 2)), "count": np.zeros(BLOCK, np.int64),
            "id": np.full(BLOCK, -1, np.int64), "miss": np.zeros(BLOCK, np.int64)}


class ParticleSet:
    """The particle set as arrays (``M`` particles, landmark capacity ``C``).

    Attributes:
        pose: ``(M, 3)`` pose means (x [m], y [m], phi [rad]) in the robot's own frame.
        pose_cov: ``(M, 3, 3)`` pose covariances (grow in prediction, reset after sampling).
        log_w: ``(M,)`` log-weights (normalised so that ``logsumexp == 0``).
        lm_mean: ``(M, C, 2)`` landmark means [m].
        lm_cov: ``(M, C, 2, 2)`` landmark covariances [m^2].
        lm_sig: ``(M, C, 2)`` running means of the landmark signatures (width, z) [m].
        lm_count: ``(M, C)`` observations behind each landmark (0: empty slot).
        lm_id: ``(M, C)`` landmark ids (true ids, or creation tags under unknown association).
        lm_miss: ``(M, C)`` scans in which a landmark was in view but no observation came near
            it (FastSLAM's spurious-landmark drop; unused, and not kept, under known association).
        n_lm: ``(M,)`` landmarks held by each particle (slots ``0..n_lm-1`` are used).

    Landmark storage is block-shared with copy-on-write (a flat version of Montemerlo's
    landmark tree): slots are grouped in blocks of :data:`BLOCK`; a table ``(M, C / BLOCK)``
    names each particle's blocks in a pool, with a reference count per pool block. Resampling
    copies only the table (``O(M C / BLOCK)`` integers, not ``O(M C)`` landmarks); a write to a
    block that other particles share first copies that block. Pool block 0 is the blank block
    every empty slot starts in. ``lm_*`` read as (copied, read-only) dense arrays and can be
    assigned whole; the filter itself goes through :meth:`gather` and :meth:`scatter`.
    """

    def __init__(self, pose: FloatArray, pose_cov: FloatArray, log_w: FloatArray,
                 n_lm: IntArray, n_blocks: int) -> None:
        self.pose = pose
        self.pose_cov = pose_cov
        self.log_w = log_w
        self.n_lm = n_lm
        M = int(pose.shape[0])
        blank = _blank_block()
        self._pool = {k: np.broadcast_to(v, (1,) + v.shape).copy() for k, v in blank.items()}
        # (M, C / BLOCK), stored column-major: one column (a block of slots in every
        # particle) is contiguous, which is how scans and resampling walk it
        self._table = np.zeros((M, int(n_blocks)), np.int64, order="F")
        self._refs = np.zeros(1, np.int64)
        self._free = np.zeros(0, np.int64)
        #: False after a compiled resampling, which leaves the reference counts to be recounted
        #: when needed (:meth:`_make_refs_exact`); the free list stays valid but may miss blocks
        self._refs_exact = True
        #: whether a non-zero signature was ever stored (else every running mean is zero)
        self.has_signatures = False
        self._items: dict[str, tuple[NDArray[Any], NDArray[Any]]] = {}

    @classmethod
    def create(cls, n_particles: int, initial_pose: ArrayLike = (0.0, 0.0, 0.0),
               capacity: int = 16) -> ParticleSet:
        M = int(n_particles)
        C = max(int(capacity), 1)
        pose = np.tile(np.asarray(initial_pose, dtype=float).reshape(1, 3), (M, 1))
        return cls(pose=pose, pose_cov=np.tile(np.eye(3) * POSE_RESET_VAR, (M, 1, 1)),
                   log_w=np.full(M, -math.log(M)), n_lm=np.zeros(M, np.int64),
                   n_blocks=-(-C // BLOCK))

    @property
    def n_particles(self) -> int:
        return int(self.pose.shape[0])

    def checked_log_w(self) -> FloatArray:
        """The log-weights as a C-contiguous float64 ``(M,)`` array (for the kernels)."""
        lw = self.log_w
        if not (isinstance(lw, np.ndarray) and lw.dtype == np.float64 and lw.ndim == 1
                and lw.flags.c_contiguous):
            lw = np.ascontiguousarray(lw, dtype=np.float64).reshape(-1)
        return lw

    def contiguous_pose(self) -> FloatArray:
        """The pose array itself, made C-contiguous float64 first if it is not (for the
        compiled kernels, which move it in place)."""
        x = self.pose
        if x.dtype != np.float64 or not x.flags.c_contiguous or not x.flags.writeable:
            self.pose = x = np.array(x, dtype=np.float64, order="C")
        return x

    @property
    def pose_cov(self) -> FloatArray:
        """``(M, 3, 3)`` pose covariances: a view of the storage (in-place writes go through).

        They are stored entry-major, ``(3, 3, M)``, so that the filter's entrywise kernels read
        each entry as one contiguous row (:meth:`pose_cov_rows`); keep them symmetric (the
        filter reads the upper triangle).
        """
        return self._pcov.transpose(2, 0, 1)

    @pose_cov.setter
    def pose_cov(self, value: ArrayLike) -> None:
        P = np.broadcast_to(np.asarray(value, dtype=float), (self.n_particles, 3, 3))
        self._pcov = np.array(P.transpose(1, 2, 0), order="C")  # a writable copy

    def pose_cov_rows(self) -> Sym3:
        """Unique entries (00, 01, 02, 11, 12, 22) of the pose covariances, ``(M,)`` each."""
        c = self._pcov
        return (c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2])

    def set_pose_cov_rows(self, p: Sym3) -> None:
        """Set the pose covariances from their unique entries (as :meth:`pose_cov_rows`)."""
        c = np.empty((3, 3, self.n_particles))
        c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2] = p
        c[1, 0], c[2, 0], c[2, 1] = p[1], p[2], p[4]
        self._pcov = c

    def reset_pose_cov(self, var: float) -> None:
        """Every pose covariance ``var I``."""
        c = np.zeros((3, 3, self.n_particles))
        c[0, 0] = c[1, 1] = c[2, 2] = var
        self._pcov = c

    @property
    def capacity(self) -> int:
        return int(self._table.shape[1]) * BLOCK

    @property
    def weights(self) -> FloatArray:
        return normalise_log_weights(self.log_w)

    @property
    def pool_blocks(self) -> int:
        """Blocks held in the pool (live, free and the blank one)."""
        return int(self._refs.size)

    @property
    def live_blocks(self) -> int:
        """Distinct blocks the particles refer to (the blank block not counted)."""
        self._make_refs_exact()
        return int(np.count_nonzero(self._refs[1:]))

    def _make_refs_exact(self) -> None:
        """Make the reference counts and the free list exact (a recount of the table) if a
        compiled resampling left them stale."""
        if not self._refs_exact:
            self._recount()

    # ----------------------------------------------------------- block storage
    def _block_items(self, name: str) -> NDArray[Any]:
        """Pool of field ``name`` as a 1-d array with one opaque item per block (a view, kept
        until the pool is reallocated): block copies in one fancy assignment."""
        arr = self._pool[name]
        cached = self._items.get(name)
        if cached is None or cached[0] is not arr:
            item = np.dtype((np.void, arr.strides[0]))
            cached = self._items[name] = (arr, arr.reshape(arr.shape[0], -1).view(item)[:, 0])
        return cached[1]

    def pool_rows(self, name: str) -> NDArray[Any]:
        """Pool of field ``name`` as ``(blocks * BLOCK, ...)``: a view (pools are contiguous,
        being built by ``copy`` and ``concatenate`` only), so writes go through."""
        arr = self._pool[name]
        return arr.reshape((-1,) + arr.shape[2:])

    def locate(self, rows: NDArray[np.integer], slots: NDArray[np.integer]) -> IntArray:
        """Flat pool positions of ``(rows, slots)`` (broadcast), for :meth:`take`."""
        slots = np.asarray(slots)
        return np.asarray(self._table[rows, slots // BLOCK] * BLOCK + slots % BLOCK)

    def locate_all(self, slots: NDArray[np.integer]) -> IntArray:
        """Flat pool positions ``(K, M)`` of the same slots ``(K,)`` in every particle."""
        slots = np.asarray(slots)
        cols = self._table.T[slots // BLOCK]  # (K, M)
        cols *= BLOCK
        cols += (slots % BLOCK)[:, None]
        return np.asarray(cols)

    def take(self, name: str, flat: NDArray[np.integer]) -> NDArray[Any]:
        """Field ``name`` at flat pool positions from :meth:`locate` (valid until a write)."""
        return np.take(self.pool_rows(name), flat, axis=0)

    def gather(self, name: str, rows: NDArray[np.integer], slots: NDArray[np.integer]
               ) -> NDArray[Any]:
        """Field ``name`` (mean, cov, sig, count, id) at ``(rows, slots)`` (broadcast)."""
        return self.take(name, self.locate(rows, slots))

    def scatter(self, rows: NDArray[np.integer], slots: NDArray[np.integer],
                values: dict[str, NDArray[Any]]) -> None:
        """Write fields at ``(rows, slots)`` (1-d, equal length), copying shared blocks first."""
        sl = np.asarray(slots).ravel()
        blocks = self._owned_blocks(np.asarray(rows).ravel(), sl // BLOCK)
        flat = blocks * BLOCK + sl % BLOCK
        self._note_signatures(values)
        for name, v in values.items():
            _set_rows(self.pool_rows(name), flat, v)

    def _note_signatures(self, values: dict[str, NDArray[Any]]) -> None:
        """Set :attr:`has_signatures` when ``values`` write a non-zero signature."""
        if not self.has_signatures and "sig" in values and np.any(values["sig"]):
            self.has_signatures = True

    def _owned_blocks(self, rows: IntArray, cols: IntArray) -> IntArray:
        """Pool blocks at ``(rows, cols)`` of the table, each owned by its particle alone."""
        self._make_refs_exact()
        blocks = self._table[rows, cols]
        shared = (blocks == 0) | (self._refs[blocks] > 1)
        if shared.any():
            self._copy_shared(rows[shared], cols[shared])
            blocks = self._table[rows, cols]
        return blocks

    def _copy_shared(self, rows: IntArray, cols: IntArray, distinct: bool = False) -> None:
        """Give each ``(row, col)`` of the table (shared or blank blocks) its own copy
        (``distinct``: the pairs are known to be distinct)."""
        self._make_refs_exact()
        if distinct:
            r, c = rows, cols
        else:
            nb = self._table.shape[1]
            r, c = np.divmod(_distinct(rows * nb + cols), nb)
        if r.size == 0:
            return
        old = self._table[r, c]
        # the distinct old blocks and how many of their references are written here (by a
        # sort of the pairs: a pass over the whole pool would cost O(map size) per write)
        order = np.argsort(old, kind="stable")
        so = old[order]
        start = np.flatnonzero(np.concatenate([[True], so[1:] != so[:-1]]))
        u = so[start]
        counts = np.diff(np.append(start, so.size))
        whole = (counts == self._refs[u]) & (u != 0)  # every sharer written here
        if whole.any():
            # such a block stays with its first sharer; only the others need copies
            stay = np.ones(r.size, bool)
            stay[order[start[whole]]] = False
            r, c, old = r[stay], c[stay], old[stay]
            counts = counts - whole
        self._refs[u] -= counts
        self._refs[0] = 0
        dead = u[(u != 0) & (self._refs[u] == 0)]
        new = self._allocate_blocks(r.size)  # (dead blocks are reused only from the next call on)
        for name in self._pool:
            blocks = self._block_items(name)
            blocks[new] = blocks[old]
        self._refs[new] = 1
        self._table[r, c] = new
        if dead.size:
            self._free = np.concatenate([self._free, dead])

    def scatter_all(self, slots: IntArray, flat: IntArray | None,
                    values: dict[str, NDArray[Any]]) -> None:
        """Write fields ``(K, M, ...)`` at the same slots ``(K,)`` of every particle, given (or
        not) their flat positions from :meth:`locate_all`; shared blocks are copied first."""
        flat = self.own_all(slots, flat).ravel()
        self._note_signatures(values)
        for name, v in values.items():
            _set_rows(self.pool_rows(name), flat, v.reshape((-1,) + v.shape[2:]))

    def own_all(self, slots: IntArray, flat: IntArray | None = None) -> IntArray:
        """Make the blocks of ``slots`` ``(K,)`` writable in every particle (copying shared
        ones) and return their flat positions ``(K, M)`` (``flat``: the positions before, from
        :meth:`locate_all`, if known)."""
        self._make_refs_exact()  # (a recount moves no block: ``flat`` stays valid)
        slots = np.asarray(slots)
        if flat is None:
            flat = self.locate_all(slots)
        # the slots' distinct table columns: a particle's slots in one column share a block
        first_of: dict[int, int] = {}
        for i, col in enumerate((slots // BLOCK).tolist()):
            first_of.setdefault(col, i)
        cols = np.fromiter(first_of, np.int64, len(first_of))
        first = np.fromiter(first_of.values(), np.int64, len(first_of))
        blocks = flat[first] // BLOCK
        kk, r = np.nonzero((blocks == 0) | (self._refs[blocks] > 1))
        if kk.size:
            self._copy_shared(r, cols[kk], distinct=True)
            flat = self.locate_all(slots)
        return flat

    def reserve(self, rows: IntArray, slots: IntArray) -> None:
        """Grow the pool at once by the blocks a write at ``(rows, slots)`` can need (one
        growth of the exact size, instead of doublings that would hold twice the storage)."""
        self._make_refs_exact()
        nb = self._table.shape[1]
        key = _distinct(np.asarray(rows) * nb + np.asarray(slots) // BLOCK)
        blocks = self._table[key // nb, key % nb]
        need = int(np.count_nonzero((blocks == 0) | (self._refs[blocks] > 1)))
        if need > self._free.size:
            self._grow_pool(need - self._free.size)

    def reserve_all(self, slots: IntArray) -> None:
        """:meth:`reserve` for a write at the same ``slots`` of every particle."""
        self._make_refs_exact()
        blocks = self._table[:, _distinct(np.asarray(slots) // BLOCK)]
        need = int(np.count_nonzero((blocks == 0) | (self._refs[blocks] > 1)))
        if need > self._free.size:
            self._grow_pool(need - self._free.size)

    def _grow_pool(self, grow: int) -> None:
        """Append ``grow`` unreferenced blocks to the pool and the free list (uninitialised: a
        block is allocated only to receive a copy of a whole block)."""
        P = self._refs.size
        for k, arr in self._pool.items():
            out = np.empty((P + grow,) + arr.shape[1:], arr.dtype)  # (no transient third copy)
            out[:P] = arr
            self._pool[k] = out
        self._refs = np.concatenate([self._refs, np.zeros(grow, np.int64)])
        self._free = np.concatenate([self._free, np.arange(P, P + grow)])

    def _allocate_blocks(self, n: int) -> IntArray:
        """``n`` unused pool blocks (from the free list, else by growing the pool)."""
        if self._free.size < n:
            self._grow_pool(max(n - self._free.size, self._refs.size))
        out = self._free[:n]
        self._free = self._free[n:]
        return out

    def _recount(self) -> None:
        """Recount the references of every pool block from the table and rebuild the free
        list."""
        self._refs = np.bincount(self._table.ravel(order="K"), minlength=self._refs.size)
        self._refs[0] = 0
        free = np.flatnonzero(self._refs == 0)
        self._free = free[free != 0]
        self._refs_exact = True

    def dense(self, name: str, C: int | None = None) -> NDArray[Any]:
        """Field ``name`` of the first ``C`` slots (default all) of every particle,
        ``(M, C, ...)``: a read-only copy."""
        C = self.capacity if C is None else C
        arr = self._pool[name][self._table[:, : -(-C // BLOCK)]]
        out = arr.reshape((self.n_particles, -1) + arr.shape[3:])[:, :C]
        # a copy: an in-place write would be lost, so it raises instead (assign whole arrays)
        out.flags.writeable = False
        return out

    def _set_dense(self, name: str, value: ArrayLike) -> None:
        M, C = self.n_particles, self.capacity
        shape = (M, C) + self._pool[name].shape[2:]
        v = np.broadcast_to(np.asarray(value, dtype=self._pool[name].dtype), shape)
        rows, cols = np.divmod(np.arange(M * (C // BLOCK)), C // BLOCK)
        blocks = self._owned_blocks(rows, cols)
        self._note_signatures({name: v})
        _set_rows(self._pool[name], blocks, v.reshape((M * (C // BLOCK), BLOCK) + shape[2:]))

    @property
    def lm_mean(self) -> FloatArray:
        return self.dense("mean")

    @lm_mean.setter
    def lm_mean(self, value: ArrayLike) -> None:
        self._set_dense("mean", value)

    @property
    def lm_cov(self) -> FloatArray:
        return self.dense("cov")

    @lm_cov.setter
    def lm_cov(self, value: ArrayLike) -> None:
        self._set_dense("cov", value)

    @property
    def lm_sig(self) -> FloatArray:
        return self.dense("sig")

    @lm_sig.setter
    def lm_sig(self, value: ArrayLike) -> None:
        self._set_dense("sig", value)

    @property
    def lm_count(self) -> IntArray:
        return self.dense("count")

    @lm_count.setter
    def lm_count(self, value: ArrayLike) -> None:
        self._set_dense("count", value)

    @property
    def lm_id(self) -> IntArray:
        return self.dense("id")

    @lm_id.setter
    def lm_id(self, value: ArrayLike) -> None:
        self._set_dense("id", value)

    @property
    def lm_miss(self) -> IntArray:
        return self.dense("miss")

    def remove_landmarks(self, rows: IntArray, slots: IntArray) -> None:
        """Remove the landmarks at the distinct pairs ``(rows, slots)`` (slots below each
        particle's ``n_lm``), keeping every particle's slots ``0..n_lm-1`` dense: each freed slot
        below the particle's new count takes one of its kept landmarks from above it (moved
        whole, every field), so a particle's landmarks keep their ids, only their slots change
        (slots are internal under unknown association; the known-id slot table is not
        updated, so known association must not remove)."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        slots = np.asarray(slots, dtype=np.int64).ravel()
        if rows.size == 0:
            return
        M = self.n_particles
        gone = np.bincount(rows, minlength=M)
        new_n = self.n_lm - gone
        if np.any(new_n < 0) or np.any(slots >= self.n_lm[rows]):
            raise ValueError("remove_landmarks: a slot beyond the particle's landmarks")
        C = max(self.capacity, 1)
        key = rows * C + slots
        hole = slots < new_n[rows]
        # the slots above each new count, new_n .. n_lm - 1 (as many as the removals)
        pr = np.repeat(np.arange(M), gone)
        start = np.repeat(np.cumsum(gone) - gone, gone)
        ps_ = new_n[pr] + (np.arange(pr.size) - start)
        kept = ~np.isin(pr * C + ps_, key)
        fr, fs = pr[kept], ps_[kept]
        hk = np.sort(key[hole])
        hr, hs = np.divmod(hk, C)
        order = np.lexsort((fs, fr))  # (pairs by particle; one filler per hole)
        fr, fs = fr[order], fs[order]
        if hr.size:
            values = {name: self.gather(name, fr, fs) for name in self._pool}
            self.scatter(hr, hs, values)
        self.n_lm = new_n

    def ensure_capacity(self, needed: int) -> None:
        """Grow landmark storage (doubling) so that ``needed`` slots fit (new blocks blank)."""
        C = self.capacity
        if needed <= C:
            return
        nb = -(-max(needed, 2 * C) // BLOCK)
        pad = nb - self._table.shape[1]
        self._table = _column_major(np.concatenate(
            [self._table, np.zeros((self.n_particles, pad), np.int64)], axis=1))

    def resample_systematic(self, weights: FloatArray, offset: float) -> None:
        """:meth:`resample` with :func:`~mrslam.slam.resampling.systematic_resample`'s ancestors
        of the normalised ``weights`` for the drawn ``offset`` in ``[0, 1)``, in one compiled
        pass (:func:`mrslam.slam._kernels.resample`) that copies the table but does not recount
        it: the reference counts go stale (the compiled scan recounts the columns it writes,
        the NumPy methods the whole table, and unreferenced blocks are reclaimed when the free
        list runs out), so a resampling's cost does not grow with the map beyond the table."""
        from mrslam.slam.aot import kernels  # (loaded on first use)

        (self.pose, self._pcov, self.n_lm, self._table) = kernels().resample(
            weights, offset, self.contiguous_pose(), self._pcov,
            np.ascontiguousarray(self.n_lm, np.int64), self._table)
        self.log_w = np.full(self.n_particles, -math.log(self.n_particles))
        self._refs_exact = False

    def resample(self, index: NDArray[np.intp]) -> None:
        """Replace the set by the particles ``index``; landmark blocks are shared, not copied."""
        self.pose = self.pose[index]
        self._pcov = np.take(self._pcov, index, axis=2)
        self.n_lm = self.n_lm[index]
        self._table = _column_major(self._table[index])
        self._recount()
        self.log_w = np.full(self.n_particles, -math.log(self.n_particles))
        self._compact_if_sparse()

    def _compact_if_sparse(self) -> None:
        """Move the live blocks to the front of a pool twice their number when they fill less
        than a quarter of it (after a large first mapping, say, resampling leaves most blocks
        unreferenced): the pool's memory, and the per-resampling passes over it, then follow
        the live map, not its largest past size. In place (the live blocks move down, then
        each pool array is shrunk where it lies), so compaction needs no second pool."""
        self._make_refs_exact()
        P = self._refs.size
        n_live = P - 1 - self._free.size
        if P < _COMPACT_MIN_BLOCKS or 8 * n_live >= P:
            return
        live = np.flatnonzero(self._refs)  # (the blank block 0 has no count)
        L = live.size
        cap = 4 * (L + 1)  # (room for the copies of a few scans between reclaims)
        remap = np.zeros(P, np.int64)
        remap[live] = np.arange(1, L + 1)
        self._items = {}  # (no view of a pool array may outlive its resize)
        for arr in self._pool.values():
            arr[1:L + 1] = arr[live]  # (live[i] >= i + 1: every block moves down)
            arr.resize((cap,) + arr.shape[1:], refcheck=False)
            arr[L + 1:] = arr[0]
        self._table = _column_major(remap[self._table])
        refs = np.zeros(cap, np.int64)
        refs[1:L + 1] = self._refs[live]
        self._refs = refs
        self._free = np.arange(L + 1, cap)

    def __deepcopy__(self, memo: dict[int, Any]) -> ParticleSet:
        # (a generic deep copy would copy the cached block views of the pool apart from the
        # pool they view, and block copies would then land in a detached array)
        out = memo[id(self)] = self.copy()
        return out

    def copy(self) -> ParticleSet:
        """An independent copy (no storage shared with this set)."""
        out = ParticleSet(self.pose.copy(), self.pose_cov.copy(), self.log_w.copy(),
                          self.n_lm.copy(), 1)
        out._pool = {k: v.copy() for k, v in self._pool.items()}
        out._table = self._table.copy(order="F")
        out._refs = self._refs.copy()
        out._free = self._free.copy()
        out._refs_exact = self._refs_exact
        out.has_signatures = self.has_signatures
        return out
