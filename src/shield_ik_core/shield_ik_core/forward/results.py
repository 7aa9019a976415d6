"""What forward kinematics returns: the fault, one message's result, a batch's results."""

from dataclasses import dataclass, field
import functools
import math
from typing import Optional

import numpy as np

from ..rotations import quaternion_from_matrix
from .fit import left_jacobian, normalised, pose_covariance, selection
from .settings import DOF_NAMES

__all__ = ['Fault', 'ForwardResult', 'ForwardBatchResult', 'make_result']


@dataclass(frozen=True)
class Fault:
    """A detected inconsistency of the strokes.

    Attributes
    ----------
    isolated : bool
        True when one cylinder was named; False when the strokes are inconsistent but no single
        cylinder explains it (two or more faults, too little redundancy, or an ambiguity).
    cylinder : int or None
        The faulty cylinder, 1-based (None unless isolated).
    bias_m : float or None
        Its estimated bias, measured minus predicted from the refit without it (m).
    statistic, threshold : float
        The test on all used cylinders that detected the fault (chi-square sum or max |w|).
    normalised_residual : float or None
        The isolated cylinder's normalised residual w_i in the detecting fit.
    reason : str
        One line for logs and diagnostics.
    window_messages : int
        Messages the test averaged (1: this message alone); with more, ``bias_m``,
        ``statistic`` and ``normalised_residual`` are those of the window's mean residual.
    """

    isolated: bool
    cylinder: Optional[int]
    bias_m: Optional[float]
    statistic: float
    threshold: float
    normalised_residual: Optional[float]
    reason: str
    window_messages: int = 1

    def to_dict(self):
        """JSON-ready: ``{isolated, cylinder, bias_m, ...}``."""
        return {'isolated': self.isolated, 'cylinder': self.cylinder, 'bias_m': self.bias_m,
                'statistic': self.statistic, 'threshold': self.threshold,
                'normalised_residual': self.normalised_residual, 'reason': self.reason,
                'window_messages': self.window_messages}


@dataclass(eq=False)
class ForwardResult:
    """Estimated pose of {B} in {A} from the measured strokes.

    Attributes
    ----------
    position : ndarray, shape (3,)
        P, the shield origin in {A} (m).
    rotation : ndarray, shape (3, 3)
        ``ring_R_shield``.
    estimated_dofs : tuple of str
        The DOFs (from :data:`DOF_NAMES`) estimated from the strokes; the others are the prior's.
    residuals : ndarray, shape (n,)
        Measured minus predicted stroke per cylinder (m), NaN for cylinders marked invalid; an
        isolated faulty cylinder's entry is its bias (in this message).
    used : ndarray of bool, shape (n,)
        The cylinders of the final fit (the valid ones less an isolated faulty one).
    redundancy : int
        ``used.sum() - len(estimated_dofs)``, the test's degrees of freedom.
    statistic, threshold : float
        The fault test of the final fit (chi-square sum or max |w|; threshold inf and
        statistic 0 when the redundancy is 0 and nothing can be tested); with a window, of
        the window's mean residual.
    fault : Fault or None
        None when the strokes are consistent.
    iterations : int
        Gauss-Newton steps, all fits (refits for isolation included).
    singular_values : ndarray, shape (6,)
        Scaled singular values of the valid cylinders' Jacobian at the start pose, largest
        first (m of stroke per m, or per rad times the steering length); empty when the DOFs
        were fixed by the settings.
    sigma_m : float
        The sensor noise the covariance and the test assume.
    window_messages : int
        Messages the fault test averaged (1 without a window, or after a restart).
    """

    position: np.ndarray
    rotation: np.ndarray
    estimated_dofs: tuple
    residuals: np.ndarray
    used: np.ndarray
    redundancy: int
    statistic: float
    threshold: float
    fault: Optional[Fault]
    iterations: int
    singular_values: np.ndarray
    sigma_m: float
    _gram: np.ndarray = field(repr=False)
    _select: np.ndarray = field(repr=False)
    _prior_variances: np.ndarray = field(repr=False)
    _jacobian_t: np.ndarray = field(repr=False)
    _coords: list = field(repr=False)
    window_messages: int = 1

    @functools.cached_property
    def quaternion(self):
        """Orientation as a quaternion (x, y, z, w), w >= 0."""
        return quaternion_from_matrix(self.rotation)

    @functools.cached_property
    def covariance(self):
        """Covariance of the pose (6, 6) in :data:`DOF_NAMES` order (m^2, m rad, rad^2).

        Linearised at the estimate: sensor noise ``sigma^2 (J_s^T J_s)^-1`` on the estimated
        DOFs, the prior's stated variances on the others, and the prior's error carried into
        the estimated DOFs through the Jacobian (``K = (J_s^T J_s)^-1 J_s^T J_p``):
        ``C_ss = sigma^2 (J_s^T J_s)^-1 + K C_pp K^T``, ``C_sp = -K C_pp``.
        """
        return pose_covariance(self._gram, self._select, self.sigma_m ** 2,
                               self._prior_variances, left_jacobian(*self._coords[3:]))

    @property
    def standard_deviations(self):
        """Square roots of the covariance's diagonal, shape (6,)."""
        return np.sqrt(np.diagonal(self.covariance))

    @property
    def prior_dofs(self):
        """The DOFs taken from the prior."""
        return tuple(d for d in DOF_NAMES if d not in self.estimated_dofs)

    @functools.cached_property
    def normalised_residuals(self):
        """Residual over its own standard deviation, w_i = r_i / (sigma sqrt(1 - h_ii)).

        Shape (n,); NaN for unused cylinders and for those the fit forces to zero (h_ii ~ 1).
        """
        return normalised(self._gram, self._select, self._jacobian_t, self.residuals,
                          self.used, self.sigma_m)

    def to_dict(self):
        """JSON-ready summary (lists in cylinder order; quaternion x, y, z, w)."""
        return {
            'position': self.position.tolist(),
            'quaternion': self.quaternion.tolist(),
            'estimated_dofs': list(self.estimated_dofs),
            'prior_dofs': list(self.prior_dofs),
            'covariance': self.covariance.tolist(),
            'standard_deviations': self.standard_deviations.tolist(),
            'residuals': [None if not math.isfinite(r) else r for r in self.residuals.tolist()],
            'used': [bool(u) for u in self.used],
            'redundancy': self.redundancy,
            'statistic': self.statistic,
            'threshold': None if math.isinf(self.threshold) else self.threshold,
            'iterations': self.iterations,
            'fault': None if self.fault is None else self.fault.to_dict(),
        }


@dataclass(eq=False)
class ForwardBatchResult:
    """Forward kinematics of N samples; arrays with a leading sample dimension.

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
    rotations : ndarray, shape (N, 3, 3)
    estimated : ndarray of bool, shape (N, 6)
        Which DOFs (:data:`DOF_NAMES` order) came from the strokes.
    residuals : ndarray, shape (N, n)
        Measured minus predicted (m); NaN where invalid.
    used : ndarray of bool, shape (N, n)
    redundancy : ndarray of int, shape (N,)
    statistic, threshold : ndarray, shape (N,)
        The final fit's test.
    detected, isolated : ndarray of bool, shape (N,)
        A fault was detected; and one cylinder isolated.
    fault_cylinder : ndarray of int, shape (N,)
        The isolated cylinder, 1-based, 0 where none.
    fault_bias_m : ndarray, shape (N,)
        Its bias (m), NaN where none.
    detection_statistic : ndarray, shape (N,)
        The test on all valid cylinders (equals ``statistic`` where nothing was removed).
    iterations : ndarray of int, shape (N,)
    converged : ndarray of bool, shape (N,)
        False where a fit hit the iteration limit (the sample's pose is then the last iterate).
    window : int
        Messages per sample (k of strokes (N, k, n); 1 for (N, n)). With k > 1 the pose,
        residuals, ``used`` and covariance are those of each window's last message, and the
        test, isolation and ``fault_bias_m`` those of the window's mean residual.
    """

    positions: np.ndarray
    rotations: np.ndarray
    estimated: np.ndarray
    residuals: np.ndarray
    used: np.ndarray
    redundancy: np.ndarray
    statistic: np.ndarray
    threshold: np.ndarray
    detected: np.ndarray
    isolated: np.ndarray
    fault_cylinder: np.ndarray
    fault_bias_m: np.ndarray
    detection_statistic: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    sigma_m: float
    _grams: np.ndarray = field(repr=False)
    _prior_variances: np.ndarray = field(repr=False)
    _coords: np.ndarray = field(repr=False)
    window: int = 1

    @functools.cached_property
    def quaternions(self):
        """Orientations (x, y, z, w), shape (N, 4)."""
        return quaternion_from_matrix(self.rotations)

    @functools.cached_property
    def covariances(self):
        """Pose covariances (N, 6, 6), as :attr:`ForwardResult.covariance`."""
        out = np.empty((len(self.positions), 6, 6))
        for k, (gram, sel, x) in enumerate(zip(self._grams, self.estimated, self._coords)):
            out[k] = pose_covariance(gram, sel, self.sigma_m ** 2, self._prior_variances,
                                     left_jacobian(*x[3:]))
        return out

    def __len__(self):
        return len(self.positions)


def make_result(problem, fit, fault, steps, valid, used, select, singular, window_messages=1):
    """The :class:`ForwardResult` of a message's final fit.

    Parameters
    ----------
    problem : Problem
    fit : Fit
        The final fit, tested (without an isolated cylinder).
    fault : Fault or None
    steps : int
        Gauss-Newton steps of all fits.
    valid : ndarray of bool, shape (n,)
        The valid cylinders.
    used : ndarray of bool, shape (n,), or None
        ``valid`` when some are invalid, else None (the first fit's cylinders).
    select : ndarray of bool, shape (6,)
        The estimated DOFs.
    singular : ndarray
        Scaled singular values of the DOF decision.
    window_messages : int
        Messages the test averaged.

    Returns
    -------
    ForwardResult
    """
    residuals = fit.residuals
    if used is not None:
        residuals = residuals.copy()
        residuals[~valid] = np.nan
    return ForwardResult(
        fit.position, fit.rotation, selection(select.tobytes())[0], residuals,
        valid if fit.used is None else fit.used, fit.redundancy, fit.statistic, fit.threshold,
        fault, steps, singular, problem.settings.sigma_m, fit.gram, select,
        problem.prior_variances, fit.jc, fit.coords, window_messages)
