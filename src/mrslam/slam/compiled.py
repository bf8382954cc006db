"""FastSLAM 2.0's compiled path, the Python side: loading the Numba kernels and driving them.

:func:`kernels` loads the kernels on first use (the ahead-of-time build of :mod:`mrslam.slam.aot`,
else :mod:`mrslam.slam._kernels` and Numba with it), so that commands which never run FastSLAM
do not pay for them. :func:`known_scan` runs one scan of
known-id re-observations through :func:`mrslam.slam._kernels.known_scan`, giving the kernel the
particle set's raw storage (poses, pose covariances, the block table, reference counts, free
list and pool) and doing what it hands back: growing the pool when the free list runs out and
the full known-id gate when the quick one by ``Sf`` rejects an observation. The NumPy reference
of the same steps is :mod:`mrslam.slam.particle_ekf` and :func:`mrslam.slam.association.known_gate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.slam.aot import kernels
from mrslam.slam.association import IGNORE
from mrslam.slam.particles import BLOCK, ParticleSet


@dataclass
class KnownScan:
    """What :func:`known_scan` computed (nothing is stored in the particle set but the landmark
    updates and the blocks copied for them).

    Attributes:
        cols: the observations that re-observed a landmark and passed the gate.
        n_gated: re-observations the gate dropped.
        xs: ``(M, 3)`` the sampled poses.
        pcov: ``(3, 3, M)`` the pose covariances after sampling (entry-major).
        lw: ``(M,)`` the unnormalised log-weights; bad, n_bad: which samples were not finite.
        log_w, w, n_eff: the normalised log-weights, the weights and the effective sample size
            when ``ok`` (every weight finite and no sample bad), else to be computed from ``lw``.
    """

    cols: list[int]
    n_gated: int
    xs: FloatArray
    pcov: FloatArray
    lw: FloatArray
    bad: NDArray[np.bool_]
    n_bad: int
    log_w: FloatArray
    w: FloatArray
    n_eff: float
    ok: bool


def known_scan(ps: ParticleSet, row: list[int], cols: list[int], z: FloatArray,
               sig: FloatArray, R: FloatArray, eps: FloatArray, gate: float, marginal: bool,
               signatures: bool) -> KnownScan:
    """The known-id gate, copy-on-write, proposal, sample, weights and landmark updates of one
    scan in compiled passes.

    Args:
        ps: the particle set (its landmark storage is updated in place).
        row: each observation's slot (:func:`mrslam.slam.association.known_row`); a
            re-observation the gate drops becomes ``IGNORE`` here, in place.
        cols: the observations that re-observe a landmark; ``z``, ``sig`` theirs ``(K', 2)``.
        R: the range-bearing covariance; eps: ``(M, 3)`` the standard normal draws.
        gate: the chi-square threshold of the known-id gate (0: no gate).
        marginal: the marginal weighting; signatures: keep running signature means.

    Raises:
        InputError: an observation is NaN or infinite (nothing changed).
    """
    kern = kernels()
    pool = ps._pool
    n_gated = 0
    while True:
        slots = np.array([row[k] for k in cols], dtype=np.int64)
        tcols = np.array(sorted({s // BLOCK for s in slots.tolist()}), dtype=np.int64)
        (status, used, inside, xs, lw, bad, n_bad, pcov, log_w, w, n_eff, ok
         ) = kern.known_scan(ps.contiguous_pose(), ps._pcov, ps.checked_log_w(), ps._table,
                             ps._refs, ps._free, pool["mean"], pool["cov"], pool["count"],
                             pool["sig"], pool["id"], slots, tcols, z, sig, R, eps, gate,
                             marginal, signatures, not ps._refs_exact)
        if used:
            ps._free = ps._free[used:]
        if status == kern.OK:
            return KnownScan(cols, n_gated, xs, pcov, lw, bad, n_bad, log_w, w, n_eff, ok)
        if status == kern.NOT_FINITE:
            raise InputError("observations contain NaN or infinite values")
        if status == kern.GROW:
            if not ps._refs_exact:  # first reclaim what resampling left unreferenced
                ps._recount()
                ps._compact_if_sparse()
                if ps._free.size:
                    continue
            ps._grow_pool(ps._refs.size)  # (doubling, as ParticleSet._allocate_blocks grows)
            continue
        # GATE: the full test, as association.known_gate
        inside = kern.gate_votes(
            ps.contiguous_pose(), ps._pcov, kern._positions(ps._table, slots, BLOCK),
            ps.pool_rows("mean"), ps.pool_rows("cov"), z, R, ps.weights, gate)
        keep = inside >= 0.5
        if keep.any() and not keep.all():
            for k, kept in zip(cols, keep.tolist(), strict=True):
                if not kept:
                    row[k] = IGNORE
            n_gated += int(np.count_nonzero(~keep))
            z, sig = z[keep], sig[keep]
            cols = [k for k, kept in zip(cols, keep.tolist(), strict=True) if kept]
        gate = 0.0

