"""The result every alignment method returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mrslam.errors import AlignmentError

AlignmentMethod = Literal["data_association", "inter_robot", "fused"]


def _frozen(arr: NDArray[np.generic]) -> NDArray[np.generic]:
    out = np.array(arr)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """An estimate of ``T_self_other``: the transform mapping points of the other map ``m'`` into
    the self (leader) map ``m``, ``p_m = R(theta) p_m' + d`` (NOTES.md convention).

    Attributes:
        T: ``(3,)`` ``(dx [m], dy [m], theta [rad])``; NaN when ``success`` is False.
        cov: ``(3, 3)`` covariance of ``T`` [m^2, m rad, rad^2] (first order); NaN on failure.
        method: which evidence produced ``T``.
        success: whether ``T`` is usable.
        reason: human-readable account of the outcome (why it failed, what was done).
        supports: ``(K, 2)`` int64 one-to-one landmark correspondences behind ``T`` as
            ``(index in m, index in m')`` (rows of the maps' arrays, not landmark ids); empty for
            the inter-robot method.
        score: number of supports of the winning RANSAC hypothesis (paper, section III.A step c);
            for ``fused`` the number of correspondences used; 0 for inter-robot.
        n_hypotheses: number of admissible two-pair hypotheses scored (RANSAC).
        runner_up_score: support count of the best hypothesis clearly distinct from the winner
            (it moves the winner's supported landmarks by a median of more than
            ``distinct_factor * th2``); close to ``score`` means the map is ambiguous
            (repetitive). Chance supports of random hypotheses set its floor.
        rms_residual_m: RMS of the supports' position residuals [m] under ``T``.
        chi2: sum of squared Mahalanobis residuals of the supports under ``T``.
        T_hypothesis: ``(3,)`` the unrefined winning hypothesis (NaN if not applicable).
    """

    T: NDArray[np.float64]
    cov: NDArray[np.float64]
    method: AlignmentMethod
    success: bool
    reason: str
    supports: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    score: int = 0
    n_hypotheses: int = 0
    runner_up_score: int = 0
    rms_residual_m: float = float("nan")
    chi2: float = float("nan")
    T_hypothesis: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))

    def __post_init__(self) -> None:
        shapes = {"T": (3,), "cov": (3, 3), "T_hypothesis": (3,)}
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name), dtype=np.float64).reshape(shape)
            object.__setattr__(self, name, _frozen(arr))
        sup = np.asarray(self.supports, dtype=np.int64).reshape(-1, 2)
        object.__setattr__(self, "supports", _frozen(sup))

    @property
    def ambiguity(self) -> float:
        """``runner_up_score / score`` in ``[0, 1]`` (0 when there is no score)."""
        return float(self.runner_up_score) / self.score if self.score > 0 else 0.0

    def require(self) -> AlignmentResult:
        """``self`` if successful, else raise :class:`AlignmentError` with the reason."""
        if not self.success:
            raise AlignmentError(f"{self.method} alignment failed: {self.reason}")
        return self

    @classmethod
    def failure(cls, method: AlignmentMethod, reason: str, **extra: object) -> AlignmentResult:
        """A result with ``success=False``, NaN transform and covariance."""
        return cls(
            T=np.full(3, np.nan),
            cov=np.full((3, 3), np.nan),
            method=method,
            success=False,
            reason=reason,
            **extra,  # type: ignore[arg-type]
        )
