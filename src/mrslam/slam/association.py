"""Data association of FastSLAM 2.0: which landmark slot each observation re-observes.

Known association (observations carry landmark ids): :func:`known_row` gives every particle
the same slots, and :func:`known_gate` drops a re-observation that the chi-square gate rejects
for most of the weight. Unknown association, per particle: nearest neighbour by normalised
innovation squared (:func:`nearest_neighbour`), the signature loop closure
(:func:`signature_loop_closure`) and one observation per landmark and scan
(:func:`one_observation_per_landmark`). :class:`Matches` holds a scan's re-observations and
the quantities the gate, the proposal and the landmark update share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray, IntArray
from mrslam.geometry import wrap_angle_fast
from mrslam.slam._linalg import Innovation, _innovation, _inv2, _obs_jacobians
from mrslam.slam.particles import ParticleSet

#: association codes: a first sighting (a new landmark), an observation left out
NEW = -1
IGNORE = -2


@dataclass
class Matches:
    """The re-observations of one scan.

    Under known association every particle matches the same observations to the same slots
    (``uniform``): ``slots`` is ``(K',)`` and ``z``/``sig`` hold just the matched observations.
    Otherwise ``slots`` is ``(K, M)`` with ``valid`` marking the matched entries. Per-match
    arrays are observation-major, ``(K, M, ...)``.

    The matched landmarks' pool positions, fields and innovations at the predicted pose are
    computed once per scan and shared by the gate, the proposal and the landmark update
    (:meth:`scatter` drops them: a write can move landmarks to copied blocks).
    """

    uniform: bool
    z: FloatArray
    sig: FloatArray
    slots: IntArray
    valid: NDArray[np.bool_] | None
    _flat: IntArray | None = None
    _fields: dict[str, NDArray[Any]] = field(default_factory=dict)
    _inn: Innovation | None = None
    _solve: tuple[FloatArray, ...] | None = None

    @classmethod
    def build(cls, A: IntArray, z: FloatArray, sig: FloatArray, uniform: bool) -> Matches:
        if uniform:
            cols = np.flatnonzero(A[0] >= 0)
            return cls(True, z[cols], sig[cols], A[0, cols], None)
        valid = A >= 0
        return cls(False, z, sig, np.ascontiguousarray(np.where(valid, A, 0).T),
                   np.ascontiguousarray(valid.T))

    @property
    def empty(self) -> bool:
        return self.slots.size == 0 if self.uniform else not bool(self.valid is not None
                                                                  and self.valid.any())

    def positions(self, ps: ParticleSet) -> IntArray:
        """Flat pool positions of the matched landmarks, ``(K, M)`` (until :meth:`scatter`)."""
        if self._flat is None:
            self._flat = (ps.locate_all(self.slots) if self.uniform
                          else ps.locate(np.arange(ps.n_particles), self.slots))
        return self._flat

    def gather(self, ps: ParticleSet, name: str) -> NDArray[Any]:
        """Field ``name`` of every particle's matched landmarks: ``(K, M, ...)`` (read-only
        use: the array is shared with later calls until :meth:`scatter`)."""
        out = self._fields.get(name)
        if out is None:
            out = self._fields[name] = ps.take(name, self.positions(ps))
        return out

    def innovation(self, ps: ParticleSet, R: FloatArray) -> Innovation:
        """:func:`_innovation` of the matched landmarks at the particles' current poses."""
        if self._inn is None:
            self._inn = _innovation(ps.pose, self.gather(ps, "mean"), self.gather(ps, "cov"),
                                    self.z, R, gain=False)
        return self._inn

    def sf_solve(self, ps: ParticleSet, R: FloatArray) -> tuple[FloatArray, ...]:
        """``(det, i00, m01, i11, t0, t1)`` at the particles' current poses:
        ``Sf^-1 = [[i00, -m01], [-m01, i11]]`` (zero where a particle does not match),
        ``det = det(Sf)`` and ``t = Sf^-1 v``."""
        if self._solve is None:
            v0, v1, _, _, (s00, s01, s11) = self.innovation(ps, R)
            det = s00 * s11
            det -= s01 * s01
            w = 1.0 / det if self.valid is None else self.valid / det
            i00 = s11 * w
            m01 = s01 * w
            i11 = s00 * w
            t0 = i00 * v0
            t0 -= m01 * v1
            t1 = i11 * v1
            t1 -= m01 * v0
            self._solve = (det, i00, m01, i11, t0, t1)
        return self._solve

    def forget(self) -> None:
        """Drop everything cached (after a write to the matched landmarks)."""
        self._flat = None
        self._fields = {}
        self._inn = None
        self._solve = None

    def drop_predicted(self) -> None:
        """Forget the innovations at the predicted pose (the gathered fields stay)."""
        self._inn = None
        self._solve = None

    def subset(self, keep: NDArray[np.bool_]) -> Matches:
        """The matches of the observations ``keep`` ``(K',)`` (uniform matches only)."""
        def cut(a: NDArray[Any]) -> NDArray[Any]:
            return a[keep]

        inn = None
        if self._inn is not None:
            v0, v1, hm, q, sf = self._inn
            inn = (cut(v0), cut(v1), tuple(map(cut, hm)), tuple(map(cut, q)),
                   tuple(map(cut, sf)))
        return Matches(True, self.z[keep], self.sig[keep], self.slots[keep], None,
                        None if self._flat is None else cut(self._flat),
                        {k: cut(v) for k, v in self._fields.items()}, inn,
                        None if self._solve is None else tuple(map(cut, self._solve)))

    def scatter(self, ps: ParticleSet, values: dict[str, NDArray[Any]]) -> None:
        """Write ``values`` (field name -> ``(K, M, ...)``) into the matched landmarks."""
        if self.valid is not None:
            kk, rr = np.nonzero(self.valid)
            ps.scatter(rr, self.slots[kk, rr], {k: v[kk, rr] for k, v in values.items()})
        else:
            ps.scatter_all(self.slots, self._flat, values)
        self.forget()


def known_row(slot_of_id: dict[int, int], ids: IntArray) -> list[int]:
    """Each observation's slot under known association (``slot_of_id``: the slot of every id
    mapped so far), ``NEW`` for a first sighting; a second observation of one id in a scan is
    ``IGNORE`` (the first one is kept)."""
    id_list = ids.tolist()
    get = slot_of_id.get
    row = [get(i, NEW) for i in id_list]
    if len(set(id_list)) < len(id_list):
        seen: set[int] = set()
        for k, i in enumerate(id_list):
            if i in seen:
                row[k] = IGNORE
            seen.add(i)
    return row


def known_gate(ps: ParticleSet, matches: Matches, R: FloatArray, probability: float
               ) -> NDArray[np.bool_]:
    """Chi-square gate of known-id re-observations: which of ``matches`` to keep ``(K',)``.

    Each particle's normalised innovation squared ``v^T S^-1 v`` with
    ``S = H_x P_v H_x^T + H_m P H_m^T + R`` (``R`` the range-bearing covariance) is compared
    with the chi-square(2) quantile ``-2 ln(1 - probability)``; an observation that lies
    outside the gate for more than half of the weight is dropped in every particle
    (known association keeps one matching for all particles), provided another
    re-observation of the scan is inside it: when none is, the pose estimate is off rather
    than every measurement, and gating them all would keep it off (the filter would never
    recover). So a lone outlier in a scan of one re-observation passes. First sightings of
    an id cannot be gated: there is nothing to predict them from.
    """
    keep = np.ones(matches.slots.size, bool)
    if probability >= 1.0 or keep.size == 1:
        return keep  # (a lone re-observation always passes, see above)
    gate = -2.0 * math.log1p(-probability)
    w = ps.weights
    v0, v1, (a, b, c, e), _, (s00, s01, s11) = matches.innovation(ps, R)
    # S >= Sf, so v^T S^-1 v <= v^T Sf^-1 v: inside the gate by Sf alone for half of the
    # weight is inside it by S (the usual case; the proposal reuses Sf^-1 v)
    _, _, _, _, t0, t1 = matches.sf_solve(ps, R)
    nis_f = v0 * t0
    nis_f += v1 * t1
    if np.all((nis_f < gate).astype(float) @ w >= 0.5):
        return keep
    # S = Sf + H_x Pv H_x^T entrywise, H_x = -h with h = [[a, b, 0], [c, e, 1]]: the
    # columns y = Pv h_0^T and u = Pv h_1^T first
    p00, p01, p02, p11, p12, p22 = ps.pose_cov_rows()
    y0 = a * p00
    y0 += b * p01
    y1 = a * p01
    y1 += b * p11
    S00 = a * y0
    S00 += b * y1
    S00 += s00
    u0 = c * p00
    u0 += e * p01
    u0 += p02
    u1 = c * p01
    u1 += e * p11
    u1 += p12
    S01 = a * u0
    S01 += b * u1
    S01 += s01
    S11 = c * p02
    S11 += e * p12
    S11 += p22
    S11 += c * u0
    S11 += e * u1
    S11 += s11
    # v^T S^-1 v < gate  <=>  v^T adj(S) v < gate det(S)  (S is positive definite)
    num = v0 * S11
    num -= (2.0 * v1) * S01
    num *= v0
    num += (v1 * v1) * S00
    det = S00 * S11
    det -= S01 * S01
    det *= gate
    inside = (num < det).astype(float) @ w
    if not np.any(inside >= 0.5):
        return keep  # nothing in the scan fits: the pose is off, not every measurement
    return np.asarray(inside >= 0.5)


def nearest_neighbour(ps: ParticleSet, z: FloatArray, R: FloatArray, gate_reject: float,
                      gate_augment: float
                      ) -> tuple[IntArray, FloatArray, FloatArray, NDArray[np.bool_],
                                 NDArray[np.bool_]] | None:
    """Unknown association, per particle: each observation ``z`` ``(K, 2)`` to the landmark of
    least normalised innovation squared (``S = H_x P_v H_x^T + H_m P H_m^T + R``), accepted
    below ``gate_reject``, a new landmark above ``gate_augment`` and ignored between the two.

    Returns the slots ``A`` ``(M, K)`` (or ``NEW``, ``IGNORE``), their NIS ``(M, K)``, the
    landmark means ``(M, C, 2)`` of the first ``C`` slots, which of those slots each
    particle holds ``(M, C)`` and which landmarks some observation lies near (NIS below
    ``gate_augment``: not evidence that the landmark is absent) ``(M, C)``; None when no
    particle holds a landmark (every observation is new). Two observations may still pick one
    landmark (:func:`one_observation_per_landmark`).
    """
    C = int(ps.n_lm.max())
    if C == 0:
        return None
    mu = ps.dense("mean", C)
    P = ps.dense("cov", C)
    xv = ps.pose
    zhat, Hx, Hm = _obs_jacobians(xv[:, None, :], mu)
    S = Hm @ P @ np.swapaxes(Hm, -1, -2)
    S += Hx @ ps.pose_cov[:, None] @ np.swapaxes(Hx, -1, -2)
    S += R
    Sinv, _ = _inv2(S)
    v = z[None, :, None, :] - zhat[:, None, :, :]  # (M, K, C, 2)
    v[..., 1] = wrap_angle_fast(v[..., 1])
    nis = np.einsum("mkci,mcij,mkcj->mkc", v, Sinv, v)
    exists = np.arange(C)[None, :] < ps.n_lm[:, None]
    nis = np.where(exists[:, None, :], nis, np.inf)
    best = np.argmin(nis, axis=2)
    best_nis = np.take_along_axis(nis, best[..., None], axis=2)[..., 0]
    A = np.where(best_nis < gate_reject, best,
                 np.where(best_nis > gate_augment, NEW, IGNORE)).astype(np.int64)
    near = np.asarray((nis < gate_augment).any(axis=1))
    return A, best_nis, mu, exists, near


def one_observation_per_landmark(A: IntArray, best_nis: FloatArray) -> None:
    """Where two observations of a scan picked one landmark in a particle, the one of smaller
    NIS ``best_nis`` ``(M, K)`` keeps it and the other is ``IGNORE`` (in place on ``A``)."""
    K = A.shape[1]
    for k1 in range(K):
        for k2 in range(k1 + 1, K):
            clash = (A[:, k1] == A[:, k2]) & (A[:, k1] >= 0)
            if clash.any():
                lose2 = clash & (best_nis[:, k1] <= best_nis[:, k2])
                lose1 = clash & ~lose2
                A[lose2, k2] = IGNORE
                A[lose1, k1] = IGNORE


def clearly_nearest(first_m: FloatArray | float, second_m: FloatArray | float
                    ) -> NDArray[np.bool_]:
    """The signature loop closure's ratio test on the distances [m] to the nearest and the
    next compatible landmark: the nearest is taken if the next is more than twice as far, or
    less than 2 m farther (two candidates within a few metres of each other are no ambiguity
    about where the landmark is; drift moves neighbouring landmarks alike)."""
    first, second = np.asarray(first_m), np.asarray(second_m)
    return np.asarray((second > 2.0 * first) | (second - first < 2.0))


def signature_loop_closure(ps: ParticleSet, A: IntArray, z: FloatArray, sig: FloatArray,
                           mu: FloatArray, exists: NDArray[np.bool_], best_nis: FloatArray,
                           signature_cov: ArrayLike, radius_m: float, signature_gate: float,
                           gate_reject: float) -> None:
    """Re-identify landmarks the pose gates would map again (in place on ``A``).

    An observation that no landmark explains geometrically (it would become a new landmark)
    is matched to an existing landmark whose signature (width, z) is compatible with the
    measured one (Mahalanobis distance below ``signature_gate``, with the measurement's
    variance ``signature_cov`` and the landmark's running-mean variance) and which lies within
    ``radius_m`` of where the observation places it: the nearest such landmark, if the next one
    is more than twice as far (or less than 2 m farther). This is the loop closure the pose
    gates cannot make once every particle has drifted the same way. ``A``, ``mu``,
    ``exists`` and ``best_nis`` are as :func:`nearest_neighbour` gives them; a match made here
    gets the NIS ``gate_reject`` (it loses any clash with a gated one).
    """
    new = A == NEW
    if not new.any():
        return
    C = mu.shape[1]
    var = np.diag(np.asarray(signature_cov, dtype=float))
    x = ps.pose
    a = z[None, :, 1] + x[:, None, 2]
    px = x[:, None, 0] + z[None, :, 0] * np.cos(a)  # (M, K)
    py = x[:, None, 1] + z[None, :, 0] * np.sin(a)
    d2 = (mu[:, None, :, 0] - px[..., None]) ** 2 + (mu[:, None, :, 1] - py[..., None]) ** 2
    cnt = np.maximum(ps.dense("count", C), 1)[:, None, :]
    dsig = sig[None, :, None, :] - ps.dense("sig", C)[:, None]  # (M, K, C, 2)
    m2 = np.sum(dsig * dsig / var, axis=-1) / (1.0 + 1.0 / cnt)
    cand = (exists[:, None, :] & (d2 < radius_m ** 2) & (m2 < signature_gate))
    # among compatible signatures the nearest landmark, if clearly nearer than the next
    # (drift moves neighbouring landmarks alike): a distance ratio test
    dist = np.where(cand, np.sqrt(d2), np.inf)
    order = np.argsort(dist, axis=2)
    pick = order[..., 0]
    first = np.take_along_axis(dist, order[..., :1], axis=2)[..., 0]
    second = (np.take_along_axis(dist, order[..., 1:2], axis=2)[..., 0] if C > 1
              else np.full_like(first, np.inf))
    with np.errstate(invalid="ignore"):  # inf - inf where there is no second candidate
        clear = clearly_nearest(first, second)
    ok = new & np.isfinite(first) & clear
    A[ok] = pick[ok]
    best_nis[ok] = gate_reject  # such a match loses any clash with a gated one


def in_view_unmatched(pose: FloatArray, A: IntArray, mu: FloatArray,
                      candidates: NDArray[np.bool_], view_range_m: float,
                      view_half_angle_rad: float) -> NDArray[np.bool_]:
    """Which landmarks ``(M, C)`` (means ``mu`` ``(M, C, 2)``) each particle had in view at its
    pose ``(M, 3)`` (range below ``view_range_m``, bearing within ``view_half_angle_rad`` of
    the heading) among ``candidates`` (held, no observation near) and did not match in ``A``
    ``(M, K)``: a miss of FastSLAM's spurious-landmark drop."""
    dx = mu[..., 0] - pose[:, 0:1]
    dy = mu[..., 1] - pose[:, 1:2]
    out = candidates & (dx * dx + dy * dy < view_range_m ** 2)
    if view_half_angle_rad < math.pi:
        off = np.abs(wrap_angle_fast(np.arctan2(dy, dx) - pose[:, 2:3]))
        out &= off < view_half_angle_rad
    rr, kk = np.nonzero(A >= 0)
    out[rr, A[rr, kk]] = False
    return out


def count_misses(ps: ParticleSet, missed: NDArray[np.bool_], drop_misses: int) -> int:
    """Add one miss to the landmarks ``missed`` ``(M, C)`` (:func:`in_view_unmatched`, slots
    as at the association) and remove those whose misses reached ``drop_misses`` times their
    observations (the log-odds of existence ``count - misses / drop_misses`` at zero); how
    many were removed (summed over the particles)."""
    if not missed.any():
        return 0
    rr, ss = np.nonzero(missed)
    miss = ps.gather("miss", rr, ss) + 1
    drop = miss >= drop_misses * ps.gather("count", rr, ss)
    ps.scatter(rr, ss, {"miss": miss})
    if drop.any():
        ps.remove_landmarks(rr[drop], ss[drop])
    return int(np.count_nonzero(drop))
