"""Names, the error type and the validated settings of forward kinematics."""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

__all__ = ['DOF_NAMES', 'DETECTORS', 'MIN_VALID_CYLINDERS', 'ForwardKinematicsError',
           'ForwardSettings']

#: Names of the six pose DOFs, in the order of covariances and masks.
DOF_NAMES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
#: Fault detectors: the global chi-square test, or Baarda's max normalised residual (w) test.
DETECTORS = ('chi2', 'max_normalised')
#: Fewest valid cylinders accepted.
MIN_VALID_CYLINDERS = 3


class ForwardKinematicsError(ValueError):
    """Forward kinematics cannot be done with these inputs; names the value and what was wrong."""


@dataclass(frozen=True)
class ForwardSettings:
    """Parameters of the estimator and the fault test, validated once.

    Attributes
    ----------
    sigma_m : float
        Standard deviation of each stroke sensor's noise (m), the same for all; default 0.1 mm.
    alpha : float
        False-alarm probability of the fault test per estimate; default 1e-3.
    detector : {'chi2', 'max_normalised'}
        'chi2': sum of squared weighted residuals against the chi-square quantile with
        ``used - estimated DOFs`` degrees of freedom. 'max_normalised': the largest
        normalised residual |w_i| against the two-sided normal quantile at alpha / used
        (Baarda's data snooping; more powerful against one faulty sensor).
    isolate : bool
        Try to isolate a detected fault (remove the suspect, refit, re-test).
    prior_sigma_position_m, prior_sigma_angle_rad : float
        Stated standard deviations of the prior pose's position and attitude (m, rad), used
        for the DOFs taken from the prior (their covariance, and what their error does to the
        estimated ones). Default 10 mm and 0.1 deg.
    min_singular_ratio : float
        A direction whose scaled singular value is below this fraction of the largest is
        taken from the prior (default 0.05: the strokes would see it 20 times worse than the
        best one).
    estimated_dofs : tuple of str, optional
        Fix the estimated DOFs (names from :data:`DOF_NAMES`) instead of deciding them.
    stroke_margin_m : float
        A valid stroke may lie this far outside [stroke_min, stroke_max] (sensor noise, end
        stops); further is an error. Default 10 mm.
    max_iterations : int
        Gauss-Newton steps per fit before giving up (:class:`ForwardKinematicsError`).
    window : int
        Messages the fault test of :class:`ForwardEstimator` averages (>= 1; default 1, each
        message tested alone). With k > 1 the test and the isolation run on the mean residual
        vector of the last k messages fitted on the same valid cylinders, whose noise is
        sigma / sqrt(k): a persistent bias of b sigma is tested as b sqrt(k) sigma, reached k
        messages after its onset. The window restarts when the valid cylinders change or the
        pose moves 5 cm (or about 1 deg) from its oldest message. :func:`forward` tests one
        message (window 1 only); :func:`forward_batch` takes windows as strokes (N, k, n).
    """

    sigma_m: float = 1e-4
    alpha: float = 1e-3
    detector: str = 'chi2'
    isolate: bool = True
    prior_sigma_position_m: float = 0.01
    prior_sigma_angle_rad: float = math.radians(0.1)
    min_singular_ratio: float = 0.05
    estimated_dofs: Optional[tuple] = None
    stroke_margin_m: float = 0.01
    max_iterations: int = 20
    window: int = 1

    def __post_init__(self):
        def positive(name, value, upper=math.inf, closed=False):
            ok = (isinstance(value, (int, float, np.floating, np.integer))
                  and not isinstance(value, bool) and (0.0 <= value if closed else 0.0 < value)
                  and value < upper)
            if not ok:
                bound = '' if upper == math.inf else f' and < {upper:g}'
                raise ForwardKinematicsError(f'{name} = {value!r}: expected a finite number '
                                             f'{">=" if closed else ">"} 0{bound}')
            object.__setattr__(self, name, float(value))
        positive('sigma_m', self.sigma_m)
        positive('alpha', self.alpha, 1.0)
        positive('prior_sigma_position_m', self.prior_sigma_position_m)
        positive('prior_sigma_angle_rad', self.prior_sigma_angle_rad)
        positive('min_singular_ratio', self.min_singular_ratio, 1.0)
        positive('stroke_margin_m', self.stroke_margin_m, closed=True)
        if self.detector not in DETECTORS:
            raise ForwardKinematicsError(f'detector = {self.detector!r}: expected one of '
                                         f'{", ".join(DETECTORS)}')
        if not isinstance(self.isolate, (bool, np.bool_)):
            raise ForwardKinematicsError(f'isolate = {self.isolate!r}: expected True or False')
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, (int, np.integer)) or it < 1:
            raise ForwardKinematicsError(f'max_iterations = {it!r}: expected an integer >= 1')
        k = self.window
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ForwardKinematicsError(f'window = {k!r}: expected an integer >= 1 (messages)')
        object.__setattr__(self, 'window', int(k))
        if self.estimated_dofs is not None:
            names = self.estimated_dofs
            if isinstance(names, str) or not all(isinstance(d, str) for d in names) \
                    or not names or len(set(names)) != len(names) \
                    or not set(names) <= set(DOF_NAMES):
                raise ForwardKinematicsError(
                    f'estimated_dofs = {names!r}: expected distinct names from '
                    f'{", ".join(DOF_NAMES)}')
            object.__setattr__(self, 'estimated_dofs',
                               tuple(d for d in DOF_NAMES if d in names))

    @property
    def prior_variances(self):
        """Prior variances of the six DOFs (m^2, rad^2), shape (6,)."""
        p, a = self.prior_sigma_position_m ** 2, self.prior_sigma_angle_rad ** 2
        return np.array([p, p, p, a, a, a])
