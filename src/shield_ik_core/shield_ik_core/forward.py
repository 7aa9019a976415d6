"""Forward kinematics from measured strokes, and stroke-sensor fault detection and isolation.

The pose of the shield {B} in the ring {A} is estimated from the n measured strokes by weighted
Gauss-Newton on SO(3): the strokes and their Jacobian come from :func:`.kinematics.solve`
(Eq. 8 and the rows ``J_i = [u_i^T, (R B_i x u_i)^T]`` of Eq. 19, 22), and a step
``[dP; dtheta]`` updates the pose as ``P + dP`` and ``Exp(dtheta) R`` (``dtheta`` a rotation
vector in {A}, the increment whose rate is the angular velocity omega of Eq. 14, so the
Jacobian's rotation columns apply to it unchanged).

Degrees of freedom (DOFs), in this order everywhere (:data:`DOF_NAMES`): the position
increments x, y, z (m) and the rotation-vector increments about the ring axes x, y, z at the
shield origin (rad), named roll, pitch, yaw (to first order the Z-Y-X angles of
docs/conventions.md at small attitude). Which DOFs the strokes observe is decided from the
singular values of the full six-column Jacobian of the valid cylinders, with the rotation
columns scaled by the machine's steering length (a rotation of 1 rad moves the hinges by about
that many metres): a singular value below ``min_singular_ratio`` times the largest marks a
direction the strokes barely see, and the DOFs that best span the remaining directions are
estimated. The others stay at the prior pose (a guidance pose or the previous estimate) with the
prior's stated standard deviations. On the paper's layout (parallel cylinders) that is x, pitch
and yaw from the strokes, y, z and roll from the prior; an explicit layout with inclined
cylinders can observe all six.

Fault detection and isolation (sensor noise sigma, false-alarm probability alpha): a chi-square
test of the weighted residuals, with ``used cylinders - estimated DOFs`` degrees of freedom, or
Baarda's max normalised residual test; on detection, the cylinder with the largest normalised
residual is removed and the rest refitted and re-tested. It is isolated when the refit is
consistent and removing the runner-up instead is not; otherwise the fault is reported as not
isolated. With ``ForwardSettings.window`` = k > 1, :class:`ForwardEstimator` applies the test and
the isolation to the mean residual of its last k messages (noise sigma / sqrt(k)), for biases
that persist while the noise does not. Method, assumptions and limits: docs/forward_kinematics.md.
"""

import collections
from dataclasses import dataclass, field, replace
import functools
import math
import statistics
from typing import Optional

import numpy as np

from .kinematics import as_rotation, rotation_entries, solve
from .motion import rotation_exp, rotation_log
from .rotations import QUATERNION_NORM_TOLERANCE, quaternion_from_matrix, skew

__all__ = ['DOF_NAMES', 'DETECTORS', 'ForwardKinematicsError', 'ForwardSettings', 'Fault',
           'ForwardResult', 'ForwardBatchResult', 'ForwardEstimator', 'forward',
           'forward_batch', 'chi_square_survival', 'chi_square_quantile']

#: Names of the six pose DOFs, in the order of covariances and masks.
DOF_NAMES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
#: Fault detectors: the global chi-square test, or Baarda's max normalised residual (w) test.
DETECTORS = ('chi2', 'max_normalised')
#: Fewest valid cylinders accepted.
MIN_VALID_CYLINDERS = 3
# The iteration stops after a step below this (m, rotations times the steering length); the
# residuals are then updated to first order. What that leaves is the quadratic remainder,
# about step^2 / length < 1e-16 m, and the linear convergence of Gauss-Newton with noisy
# residuals (rate about 1e-5 here) times the step, < 1e-13 m: below the 1e-12 m promised.
_FINAL_STEP_M = 1e-8
# Cylinders whose residual the fit forces to zero (leverage h_ii ~ 1) are not tested.
_MIN_REDUNDANCY_SHARE = 1e-9
# The estimator re-decides the observed DOFs after moving this far (m, or rad x length).
_REDECIDE_M = 0.05
# A fault-test window drops messages fitted this far from the newest (m, or rad x length).
# Over 5 cm the residual projector I - H of the paper's machine changes by about 2e-5 (2-norm),
# so the window's mean residual keeps the covariance sigma^2 / k (I - H) to that order.
_WINDOW_SPAN_M = _REDECIDE_M


class ForwardKinematicsError(ValueError):
    """Forward kinematics cannot be done with these inputs; names the value and what was wrong."""


# --------------------------------------------------------------------------- chi-square
def _gamma_lower_series(a, x):
    """Regularised lower incomplete gamma P(a, x) by its power series (x < a + 1)."""
    term = total = 1.0 / a
    ap = a
    for _ in range(10000):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * 1e-17:
            break
    return total * math.exp(a * math.log(x) - x - math.lgamma(a))


def _gamma_upper_fraction(a, x):
    """Regularised upper incomplete gamma Q(a, x) by its continued fraction (x >= a + 1)."""
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return math.exp(a * math.log(x) - x - math.lgamma(a)) * h


def _chi_square_tails(x, dof):
    """(P, Q): lower and upper tail probabilities of the chi-square distribution at x."""
    if not x > 0.0:
        return 0.0, 1.0
    a, half = 0.5 * dof, 0.5 * x
    if half < a + 1.0:
        p = _gamma_lower_series(a, half)
        return p, 1.0 - p
    q = _gamma_upper_fraction(a, half)
    return 1.0 - q, q


def chi_square_survival(x, dof):
    """P(X > x) for X chi-square with ``dof`` degrees of freedom (no scipy needed).

    The regularised upper incomplete gamma Q(dof / 2, x / 2): series or continued fraction
    (Numerical Recipes' gser / gcf), relative accuracy about 1e-14.

    Parameters
    ----------
    x : float
        The statistic (dimensionless); P = 1 for x <= 0.
    dof : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        The upper tail probability, in [0, 1].

    Raises
    ------
    ForwardKinematicsError
        For ``dof`` not an integer >= 1.
    """
    return _chi_square_tails(float(x), _check_dof(dof))[1]


def _check_dof(dof):
    if isinstance(dof, bool) or not isinstance(dof, (int, np.integer)) or dof < 1:
        raise ForwardKinematicsError(f'dof = {dof!r}: expected an integer >= 1')
    return int(dof)


@functools.lru_cache(maxsize=1024)
def _quantile(probability, dof):
    upper = probability > 0.5           # solve in the smaller tail, for relative accuracy
    target = 1.0 - probability if upper else probability
    # Wilson-Hilferty: (X / k)^(1/3) is nearly normal with mean 1 - 2 / (9k), var 2 / (9k).
    z = statistics.NormalDist().inv_cdf(probability)
    v = 2.0 / (9.0 * dof)
    x = dof * max(1.0 - v + z * math.sqrt(v), 0.05) ** 3
    log_norm = 0.5 * dof * math.log(2.0) + math.lgamma(0.5 * dof)
    # Newton on log(tail(x)) - log(target): d/dx log Q = -pdf / Q, d/dx log P = pdf / P.
    for _ in range(100):
        p, q = _chi_square_tails(x, dof)
        tail = q if upper else p
        pdf = math.exp((0.5 * dof - 1.0) * math.log(x) - 0.5 * x - log_norm)
        if tail <= 0.0 or pdf <= 0.0:
            break
        step = (math.log(tail) - math.log(target)) * tail / pdf
        step = step if upper else -step
        new = x + step
        if new <= 0.0:
            new = 0.5 * x
        done = abs(new - x) <= 1e-14 * x
        x = new
        if done:
            break
    return x


def chi_square_quantile(probability, dof):
    """x with P(X <= x) = ``probability`` for X chi-square with ``dof`` degrees of freedom.

    Wilson-Hilferty's normal approximation as the start, then Newton steps on the log of the
    smaller tail probability (the regularised incomplete gamma), to about 1e-13 relative.
    Cached: a node asks for the same few thresholds again and again.

    Parameters
    ----------
    probability : float
        P(X <= x), in (0, 1).
    dof : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        The quantile x (dimensionless), > 0.

    Raises
    ------
    ForwardKinematicsError
        For a probability outside (0, 1) or ``dof`` not an integer >= 1.
    """
    probability = float(probability)
    if not 0.0 < probability < 1.0:
        raise ForwardKinematicsError(f'probability = {probability!r}: expected a value in '
                                     '(0, 1)')
    return _quantile(probability, _check_dof(dof))


@functools.lru_cache(maxsize=4096)
def _threshold(detector, alpha, redundancy, used):
    """Test threshold at false-alarm probability alpha (chi-square or |w| bound)."""
    if redundancy < 1:
        return math.inf
    if detector == 'chi2':
        return chi_square_quantile(1.0 - alpha, redundancy)
    # Bonferroni over the used cylinders, two-sided: |w| > z with P = alpha / used each.
    return math.sqrt(chi_square_quantile(1.0 - alpha / used, 1))


# --------------------------------------------------------------------------- settings, results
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


_DEFAULT_SETTINGS = ForwardSettings()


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
        return _covariance(self._gram, self._select, self.sigma_m ** 2, self._prior_variances,
                           _left_jacobian(*self._coords[3:]))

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
        return _normalised(self._gram, self._select, self._jacobian_t, self.residuals,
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


def _covariance(gram, select, noise_var, prior_var, left):
    """Covariance of the estimate's coordinates, turned into one of a perturbation at the
    estimate (position, and rotation vector ``e`` with ``R_true = Exp(e) R``: ``e = J_l d``)."""
    s = select
    p = ~s
    cov = np.zeros((6, 6))
    inv = np.linalg.inv(gram[np.ix_(s, s)])
    k = inv @ gram[np.ix_(s, p)]                      # estimated error per prior error
    cpp = np.diag(prior_var[p])
    css = noise_var * inv + k @ cpp @ k.T
    cov[np.ix_(s, s)] = css
    cov[np.ix_(s, p)] = -k @ cpp
    cov[np.ix_(p, s)] = (-k @ cpp).T
    cov[np.ix_(p, p)] = cpp
    t = np.eye(6)
    t[3:, 3:] = left
    cov = t @ cov @ t.T
    return 0.5 * (cov + cov.T)


def _normalised(gram, select, jacobian_t, residuals, used, sigma):
    """w_i = r_i / (sigma sqrt(1 - h_ii)), h = J_s (J_s^T J_s)^-1 J_s^T over the used rows."""
    js = jacobian_t[select]                                # (k, n)
    inv = np.linalg.inv(gram[np.ix_(select, select)])
    h = np.sum(js * (inv @ js), axis=0)
    share = 1.0 - h
    with np.errstate(invalid='ignore', divide='ignore'):
        w = residuals / (sigma * np.sqrt(share))
    untested = ~(share > _MIN_REDUNDANCY_SHARE)
    w[untested if used is None else (untested | ~used)] = np.nan
    return w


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
            out[k] = _covariance(gram, sel, self.sigma_m ** 2, self._prior_variances,
                                 _left_jacobian(*x[3:]))
        return out

    def __len__(self):
        return len(self.positions)


# --------------------------------------------------------------------------- input checks
def _check_strokes(problem, strokes, valid):
    """Float strokes (..., n) with invalid entries zeroed, and the validity mask."""
    machine = problem.machine
    n = problem.n
    try:
        s = np.array(strokes, dtype=float)
    except (TypeError, ValueError):
        raise ForwardKinematicsError(f'strokes = {_short(strokes)}: expected {n} numbers '
                                     '(m)') from None
    if s.shape[-1:] != (n,):
        raise ForwardKinematicsError(f'strokes has shape {s.shape}: expected ({n},) or '
                                     f'(N, {n}), one per cylinder')
    lo, hi = problem.stroke_lo, problem.stroke_hi
    if valid is None:
        # One comparison pass for the usual case; NaN fails it and is diagnosed below.
        within = (s >= lo) & (s <= hi)
        if np.count_nonzero(within) == within.size:
            return s, (problem.all_valid if s.ndim == 1 else np.ones(s.shape, dtype=bool))
        mask = np.ones(s.shape, dtype=bool)
    else:
        mask = np.asarray(valid)
        if mask.dtype != bool:
            raise ForwardKinematicsError(f'valid = {_short(valid)}: expected booleans, one per '
                                         'cylinder')
        if s.ndim == 3 and mask.shape == s.shape[:1] + s.shape[2:]:
            mask = mask[:, None, :]             # a window's messages share their valid set
        elif mask.shape not in ((n,), s.shape):
            raise ForwardKinematicsError(f'valid has shape {mask.shape}: expected ({n},) or '
                                         f'the strokes\' shape {s.shape}')
        mask = np.broadcast_to(mask, s.shape).copy()
    bad = mask & ~np.isfinite(s)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ForwardKinematicsError(f'{_where(idx)} = {float(s[tuple(idx)])!r}: expected a '
                                     'finite stroke (m), or mark the cylinder invalid')
    with np.errstate(invalid='ignore'):
        bad = mask & ((s < lo) | (s > hi))
    if bad.any():
        idx = np.argwhere(bad)[0]
        i = idx[-1]
        raise ForwardKinematicsError(
            f'{_where(idx)} = {float(s[tuple(idx)])!r} m: outside the stroke range '
            f'[{machine.stroke_min[i]:g}, {machine.stroke_max[i]:g}] m by more than '
            f'stroke_margin_m = {problem.settings.stroke_margin_m:g} m')
    count = mask.sum(axis=-1)
    if np.any(count < MIN_VALID_CYLINDERS):
        k = np.unravel_index(np.argmin(count), count.shape) if count.ndim else None
        got = int(np.min(count))
        at = '' if k is None else (f' in sample {k[0]}' if len(k) == 1
                                   else f' in sample {k[0]}, message {k[1]}')
        raise ForwardKinematicsError(f'valid: {got} valid cylinders{at}: at least '
                                     f'{MIN_VALID_CYLINDERS} are needed')
    s[~mask] = 0.0
    return s, mask


def _where(idx):
    if len(idx) == 1:
        return f'strokes[{idx[0]}] (cylinder {idx[0] + 1})'
    if len(idx) == 3:
        return (f'strokes[{idx[0]}, {idx[1]}, {idx[2]}] (sample {idx[0]}, message {idx[1]}, '
                f'cylinder {idx[2] + 1})')
    return f'strokes[{idx[0]}, {idx[1]}] (sample {idx[0]}, cylinder {idx[1] + 1})'


def _short(value):
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 80 else text[:77] + '...'


def _check_pose(machine, position, orientation, name, batch=None):
    """Position (..., 3) and rotation (..., 3, 3); default the retracted pose, zero attitude."""
    if position is None:
        position = machine.retracted_position()
    p = np.asarray(position, dtype=float)
    if p.shape[-1:] != (3,) or (batch is None and p.shape != (3,)):
        raise ForwardKinematicsError(f'{name}_position has shape {p.shape}: expected (3,)'
                                     + ('' if batch is None else ' or (N, 3)'))
    if not np.all(np.isfinite(p)):
        raise ForwardKinematicsError(f'{name}_position = {_short(p)}: expected finite numbers')
    if orientation is None:
        r = np.eye(3)
    else:
        try:
            o = np.asarray(orientation, dtype=float)
            # One pose: the kinematics' cheap screen (the full check only when it fails).
            single = rotation_entries(o, QUATERNION_NORM_TOLERANCE) if o.ndim <= 2 else None
            r = as_rotation(o) if single is None else np.array(single).reshape(3, 3)
        except ValueError as exc:
            raise ForwardKinematicsError(f'{name}_orientation: {exc}') from None
        if batch is None and r.shape != (3, 3):
            raise ForwardKinematicsError(f'{name}_orientation has shape '
                                         f'{np.shape(orientation)}: expected one quaternion '
                                         '(4,) or matrix (3, 3)')
    return p, r


def _settings(settings, options):
    if settings is None:
        return ForwardSettings(**options) if options else _DEFAULT_SETTINGS
    if not isinstance(settings, ForwardSettings):
        raise ForwardKinematicsError(f'settings = {_short(settings)}: expected a '
                                     'ForwardSettings')
    return replace(settings, **options) if options else settings


# --------------------------------------------------------------------------- DOF decision
def _scale(machine):
    length = machine.derived['steering_length']
    return np.array([1.0, 1.0, 1.0, length, length, length])


def _decide(gram, scale, settings):
    """Select the estimated DOFs from the Gram matrix J^T J of the valid cylinders.

    Returns (select (6,) bool, scaled singular values (6,), largest first).
    """
    if settings.estimated_dofs is not None:
        return np.array([d in settings.estimated_dofs for d in DOF_NAMES]), np.empty(0)
    inv = 1.0 / scale
    scaled = gram * np.outer(inv, inv)
    values, vectors = np.linalg.eigh(scaled)           # ascending
    values = np.maximum(values[::-1], 0.0)
    vectors = vectors[:, ::-1]
    singular = np.sqrt(values)
    bound = settings.min_singular_ratio * singular[0]
    strong = singular >= bound
    k = int(np.count_nonzero(strong))
    # Leverage of each DOF on the observed subspace; take the k best-aligned DOFs, checking
    # that together they are observed (a mixed weak direction could otherwise slip in).
    leverage = np.sum(vectors[:, strong] ** 2, axis=1)
    order = np.argsort(-leverage, kind='stable')
    select = np.zeros(6, dtype=bool)
    select[order[:k]] = True
    if k < 6 and np.min(leverage[select]) < 0.99:
        select[:] = False
        for j in order:
            trial = select.copy()
            trial[j] = True
            sub = scaled[np.ix_(trial, trial)]
            if np.sqrt(max(np.linalg.eigvalsh(sub)[0], 0.0)) >= bound:
                select = trial
            if np.count_nonzero(select) == k:
                break
    return select, singular


# --------------------------------------------------------------------------- one sample
class _Problem:
    """What one estimate needs, computed once: machine, settings, scales, stroke bounds."""

    def __init__(self, machine, settings):
        self.machine = machine
        self.settings = settings
        self.scale = _scale(machine)
        self.length = float(self.scale[3])
        self.n = machine.cylinder_count
        self.prior_variances = settings.prior_variances
        margin = settings.stroke_margin_m
        self.stroke_lo = machine.stroke_min - margin
        self.stroke_hi = machine.stroke_max + margin
        #: The mask of one sample with every cylinder valid (shared, read-only).
        self.all_valid = np.ones(self.n, dtype=bool)
        self.all_valid.setflags(write=False)


def _left_jacobian(x, y, z):
    """SO(3) left Jacobian J_l(theta): Exp(theta + d) = Exp(J_l d) Exp(theta), (3, 3)."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-8:
        b, c = 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    else:
        a = math.sqrt(a2)
        b, c = (1.0 - math.cos(a)) / a2, (a - math.sin(a)) / (a2 * a)
    # I + b [t]x + c [t]x^2, with [t]x^2 = t t^T - |t|^2 I.
    return np.array([[1.0 + c * (x * x - a2), c * x * y - b * z, c * x * z + b * y],
                     [c * x * y + b * z, 1.0 + c * (y * y - a2), c * y * z - b * x],
                     [c * x * z - b * y, c * y * z + b * x, 1.0 + c * (z * z - a2)]])


def _left_jacobian_batch(theta):
    """:func:`_left_jacobian` of (N, 3) rotation vectors, (N, 3, 3)."""
    a2 = np.sum(theta * theta, axis=1)[:, None, None]
    small = a2 < 1e-8
    a = np.sqrt(np.where(small, 1.0, a2))
    b = np.where(small, 0.5 - a2 / 24.0, (1.0 - np.cos(a)) / np.where(small, 1.0, a2))
    c = np.where(small, 1.0 / 6.0 - a2 / 120.0, (a - np.sin(a)) / (a * a * a))
    k = skew(theta)
    return np.eye(3) + b * k + c * (k @ k)


def _log_one(rotation):
    """Rotation vector of one rotation matrix in Python floats (motion.rotation_log near pi)."""
    (a, b, c), (d, e, f), (g, h, i) = rotation.tolist()
    cos = 0.5 * (a + e + i - 1.0)
    if cos < -0.9:
        return rotation_log(rotation).tolist()
    vx, vy, vz = h - f, c - g, d - b
    sin = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = math.atan2(sin, cos)
    scale = 0.5 + angle * angle / 12.0 if angle < 1e-6 else angle / (2.0 * sin)
    return [vx * scale, vy * scale, vz * scale]


class _Fit:
    """One converged fit: pose, its coordinates relative to the prior, residuals, test."""

    __slots__ = ('position', 'rotation', 'coords', 'residuals', 'gram', 'jc', 'used', 'steps',
                 'redundancy', 'statistic', 'threshold', 'w')


def _fit_one(problem, meas, used, prior_p, prior_r, coords, select, max_iterations):
    """Gauss-Newton over the selected coordinates; the others stay at the prior's.

    The pose is ``P = P_prior + p``, ``R = Exp(theta) R_prior`` with coordinates
    ``[p; theta]`` (``coords``, six floats, start value). The rotation rows of the Jacobian
    are those of Eq. 19, 22 times the left Jacobian of SO(3), so that the coordinates not
    estimated stay exactly at the prior's whatever the path. ``used`` is the mask of the
    cylinders used (n,), or None for all.
    """
    machine = problem.machine
    idx = _selection(select.tobytes())[1]
    used_f = None if used is None else used.astype(float)
    length = problem.length
    x = list(coords)
    steps = 0
    while True:
        turned = x[3] != 0.0 or x[4] != 0.0 or x[5] != 0.0
        rotation = rotation_exp(x[3:]).dot(prior_r) if turned else prior_r
        sol = solve(machine, [prior_p[0] + x[0], prior_p[1] + x[1], prior_p[2] + x[2]],
                    rotation)
        jt = sol.jacobian.T                # (6, n): rows [u_i, R B_i x u_i] (Eq. 19, 22)
        r = meas - sol.strokes
        # Rows [J^T in the coordinates; r]: d stroke / d theta = (R B_i x u_i)^T J_l(theta).
        if turned:
            rows = np.concatenate((jt[:3], _left_jacobian(*x[3:]).T.dot(jt[3:]), r[None]))
        else:
            rows = np.concatenate((jt, r[None]))
        # One product gives the Gram matrix J^T W J, the right-hand side J^T W r and r^T W r.
        gram_rhs = (rows if used_f is None else rows * used_f).dot(rows.T)
        g = gram_rhs.tolist()
        # Normal equations of the selected coordinates only; the others keep a zero step.
        step = _solve_selected(g, [row[6] for row in g], idx)
        steps += 1
        dp0, dp1, dp2, dt0, dt1, dt2 = step
        size = max(math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2),
                   length * math.sqrt(dt0 * dt0 + dt1 * dt1 + dt2 * dt2))
        x = [a + b for a, b in zip(x, step)]
        if size <= _FINAL_STEP_M:
            fit = _Fit()
            fit.coords = x
            fit.position = prior_p + x[:3]
            fit.rotation = rotation_exp(x[3:]).dot(prior_r)
            jc = rows[:6]
            fit.residuals = r - np.dot(step, jc)    # first order; remainder below 1e-16 m
            fit.gram, fit.jc, fit.steps = gram_rhs[:6, :6], jc, steps
            fit.used = used
            return fit
        if steps >= max_iterations:
            raise ForwardKinematicsError(
                f'no convergence in max_iterations = {max_iterations} Gauss-Newton steps: last '
                f'step {size:.3g} m > {_FINAL_STEP_M:g} m (strokes inconsistent with the '
                'machine, or a start pose too far away)')


@functools.lru_cache(maxsize=64)
def _selection(key):
    """(DOF names, indices) of a selection mask given as bytes."""
    select = np.frombuffer(key, dtype=bool)
    return tuple(d for d, s in zip(DOF_NAMES, select) if s), np.flatnonzero(select).tolist()


def _solve_selected(gram, rhs, idx):
    """Solve the normal equations of the DOFs ``idx`` by Cholesky in Python floats.

    For at most six unknowns this is cheaper than a numpy call. Returns six step entries,
    zero outside ``idx``; ForwardKinematicsError if the selected Gram matrix is singular.
    """
    k = len(idx)
    if k == 3:
        return _solve_three(gram, rhs, idx)
    low = []
    for i in range(k):
        row = gram[idx[i]]
        li = []
        for j in range(i):
            lj = low[j]
            s = row[idx[j]]
            for t in range(j):
                s -= li[t] * lj[t]
            li.append(s / lj[j])
        s = row[idx[i]]
        for t in range(i):
            s -= li[t] * li[t]
        if not s > 1e-300:
            raise _singular(idx[i])
        li.append(math.sqrt(s))
        low.append(li)
    y = []
    for i in range(k):
        s = rhs[idx[i]]
        li = low[i]
        for t in range(i):
            s -= li[t] * y[t]
        y.append(s / li[i])
    x = [0.0] * k
    for i in range(k - 1, -1, -1):
        s = y[i]
        for t in range(i + 1, k):
            s -= low[t][i] * x[t]
        x[i] = s / low[i][i]
    out = [0.0] * 6
    for i, j in enumerate(idx):
        out[j] = x[i]
    return out


def _solve_three(gram, rhs, idx):
    """:func:`_solve_selected` for three unknowns, unrolled (the paper's layout)."""
    i, j, k = idx
    gi, gj, gk = gram[i], gram[j], gram[k]
    a = gi[i]
    if not a > 1e-300:
        raise _singular(i)
    l00 = math.sqrt(a)
    l10, l20 = gj[i] / l00, gk[i] / l00
    a = gj[j] - l10 * l10
    if not a > 1e-300:
        raise _singular(j)
    l11 = math.sqrt(a)
    l21 = (gk[j] - l20 * l10) / l11
    a = gk[k] - l20 * l20 - l21 * l21
    if not a > 1e-300:
        raise _singular(k)
    l22 = math.sqrt(a)
    y0 = rhs[i] / l00
    y1 = (rhs[j] - l10 * y0) / l11
    y2 = (rhs[k] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    out = [0.0] * 6
    out[i], out[j], out[k] = x0, x1, x2
    return out


def _singular(i):
    return ForwardKinematicsError(
        f'the strokes do not determine {DOF_NAMES[i]} (singular normal equations): fix '
        'estimated_dofs or check the valid cylinders')


def _test(problem, fit, used, select, need_w=False):
    """Fill the fit's fault test: statistic, threshold, redundancy (and w when needed)."""
    settings = problem.settings
    r = fit.residuals
    m = problem.n if used is None else int(np.count_nonzero(used))
    fit.redundancy = redundancy = m - int(np.count_nonzero(select))
    fit.threshold = _threshold(settings.detector, settings.alpha, redundancy, m)
    fit.w = None
    if redundancy < 1:
        fit.statistic = 0.0
        return fit
    if settings.detector == 'chi2' and not need_w:
        ru = r if used is None else r[used]
        fit.statistic = float(ru.dot(ru)) / settings.sigma_m ** 2
        return fit
    fit.w = w = _normalised(fit.gram, select, fit.jc, r, used, settings.sigma_m)
    if settings.detector == 'chi2':
        ru = r if used is None else r[used]
        fit.statistic = float(ru.dot(ru)) / settings.sigma_m ** 2
    else:
        tested = np.abs(w[~np.isnan(w)])
        fit.statistic = float(tested.max()) if tested.size else 0.0
    return fit


def _estimate_one(problem, meas, valid, prior_p, prior_r, coords, select, singular):
    settings = problem.settings
    used = None if (valid is problem.all_valid or valid.all()) else valid
    fit = _test(problem, _fit_one(problem, meas, used, prior_p, prior_r, coords, select,
                                  settings.max_iterations), used, select)
    steps = fit.steps
    fault = None
    if fit.statistic > fit.threshold:
        fit, fault, more = _isolate(problem, meas, fit, prior_p, prior_r, select)
        steps += more
    return _result(problem, fit, fault, steps, valid, used, select, singular)


def _result(problem, fit, fault, steps, valid, used, select, singular, window_messages=1):
    residuals = fit.residuals
    if used is not None:
        residuals = residuals.copy()
        residuals[~valid] = np.nan
    return ForwardResult(
        fit.position, fit.rotation, _selection(select.tobytes())[0], residuals,
        valid if fit.used is None else fit.used, fit.redundancy, fit.statistic, fit.threshold,
        fault, steps, singular, problem.settings.sigma_m, fit.gram, select,
        problem.prior_variances, fit.jc, fit.coords, window_messages)


def _isolate(problem, meas, fit, prior_p, prior_r, select):
    """Name the faulty cylinder, or report the fault as not isolated.

    Returns (fit to report, Fault, Gauss-Newton steps of the refits).
    """
    settings = problem.settings
    statistic, threshold = fit.statistic, fit.threshold
    steps = 0

    def not_isolated(reason):
        return fit, Fault(False, None, None, statistic, threshold, None, reason), steps

    if not settings.isolate:
        return not_isolated('inconsistent strokes (isolation off)')
    if fit.redundancy < 2:
        return not_isolated(f'inconsistent strokes; redundancy {fit.redundancy} is too low to '
                            'isolate a cylinder')
    used = np.ones(problem.n, dtype=bool) if fit.used is None else fit.used
    w = fit.w if fit.w is not None else _normalised(fit.gram, select, fit.jc, fit.residuals,
                                                    used, settings.sigma_m)
    a = np.where(np.isnan(w), -1.0, np.abs(w))
    first, second = np.argsort(-a, kind='stable')[:2].tolist()
    refits = []
    for suspect in (first, second):
        keep = used.copy()
        keep[suspect] = False
        try:
            refit = _fit_one(problem, meas, keep, prior_p, prior_r, fit.coords, select,
                             settings.max_iterations)
        except ForwardKinematicsError:      # no convergence, or a DOF lost with the cylinder
            refits.append(None)
            if suspect == first:
                return not_isolated(f'inconsistent strokes; the refit without cylinder '
                                    f'{first + 1} fails')
            continue
        steps += refit.steps
        refits.append(_test(problem, refit, keep, select))
        if suspect == first and not refit.statistic <= refit.threshold:
            return not_isolated(f'inconsistent strokes, still inconsistent without cylinder '
                                f'{first + 1} (largest normalised residual {a[first]:.3g}): '
                                'more than one fault?')
    best, runner = refits
    if runner is not None and runner.statistic <= runner.threshold:
        return not_isolated(f'inconsistent strokes; removing cylinder {first + 1} or '
                            f'{second + 1} each makes them consistent: not isolated')
    bias = float(best.residuals[first])
    reason = (f'cylinder {first + 1} faulty: reads {1000 * bias:+.3f} mm against the other '
              f'{int(np.count_nonzero(best.used))} (normalised residual {w[first]:+.3g})')
    return best, Fault(True, first + 1, bias, statistic, threshold, float(w[first]),
                       reason), steps


# --------------------------------------------------------------------------- window
def _distance(p0, r0, p1, r1, length):
    """How far two poses are apart: max(|dP|, steering length x rotation angle) (m)."""
    # Angle between the rotations from the trace: cos = (trace(R0^T R1) - 1) / 2.
    cos = 0.5 * (float(r0.ravel().dot(r1.ravel())) - 1.0)
    angle = math.acos(max(-1.0, min(1.0, cos)))
    return max(math.dist(p0.tolist(), p1.tolist()), length * angle)


class _Window:
    """Residual vectors of the last messages fitted on the same cylinders and DOFs.

    The sum is kept running (two array operations a message, whatever the length).
    """

    __slots__ = ('length', 'entries', 'total', 'key')

    def __init__(self, length):
        self.length = length
        self.entries = collections.deque()
        self.total = None
        self.key = None

    def add(self, key, residuals, position, rotation, length_m):
        """Add one message's residuals (n,); returns (messages in the window, their sum).

        Restarts on a new ``key`` (valid cylinders and estimated DOFs); keeps at most
        ``length`` messages, none fitted more than ``_WINDOW_SPAN_M`` from this one.
        """
        entries = self.entries
        if key != self.key:
            entries.clear()
            self.key = key
        elif entries:
            if len(entries) >= self.length:
                self.total = self.total - entries.popleft()[0]
            while entries and _distance(entries[0][1], entries[0][2], position, rotation,
                                        length_m) > _WINDOW_SPAN_M:
                self.total = self.total - entries.popleft()[0]
        entries.append((residuals, position, rotation))
        if len(entries) == 1:
            self.total = residuals
        else:
            self.total = self.total + residuals
        return len(entries), self.total


def _estimate_windowed(problem, window, key, meas, valid, prior_p, prior_r, coords, select,
                       singular):
    """One message of :class:`ForwardEstimator` with a fault-test window.

    This message's fit on all valid cylinders joins the window; the test and the isolation
    run on the window's mean residual vector, whose noise is N(0, sigma^2 / j (I - H)) for j
    messages with independent noise and the same residual projector I - H: the same test at
    sigma / sqrt(j), the same thresholds. With j = 1 (a new or restarted window) this is
    exactly the single-message estimate.
    """
    settings = problem.settings
    used = None if (valid is problem.all_valid or valid.all()) else valid
    fit = _fit_one(problem, meas, used, prior_p, prior_r, coords, select,
                   settings.max_iterations)
    count, total = window.add(key, fit.residuals, fit.position, fit.rotation, problem.length)
    if count == 1:
        fit = _test(problem, fit, used, select)
        steps, fault = fit.steps, None
        if fit.statistic > fit.threshold:
            fit, fault, more = _isolate(problem, meas, fit, prior_p, prior_r, select)
            steps += more
        return _result(problem, fit, fault, steps, valid, used, select, singular)
    sigma = settings.sigma_m / math.sqrt(count)
    m = problem.n if used is None else int(np.count_nonzero(used))
    fit.redundancy = m - int(np.count_nonzero(select))
    fit.threshold = _threshold(settings.detector, settings.alpha, fit.redundancy, m)
    w = mean = None
    if fit.redundancy < 1:
        fit.statistic = 0.0
    elif settings.detector == 'chi2':
        # count |mean|^2 / sigma_m^2 = |sum|^2 / (count sigma_m^2).
        ru = total if used is None else total[used]
        fit.statistic = float(ru.dot(ru)) / (count * settings.sigma_m ** 2)
    else:
        mean = total / count
        w = _normalised(fit.gram, select, fit.jc, mean, used, sigma)
        tested = np.abs(w[~np.isnan(w)])
        fit.statistic = float(tested.max()) if tested.size else 0.0
    steps, fault = fit.steps, None
    if fit.statistic > fit.threshold:
        mean = total / count if mean is None else mean
        fit, fault, more = _isolate_window(problem, meas, fit, mean, count, sigma, w, prior_p,
                                           prior_r, select)
        steps += more
    return _result(problem, fit, fault, steps, valid, used, select, singular, count)


def _isolate_window(problem, meas, fit, mean, count, sigma, w, prior_p, prior_r, select):
    """:func:`_isolate` on a window's mean residual ``mean`` (n,) with noise ``sigma`` (m).

    By the deletion identities of linear least squares: with the residual projector
    P = I - H of the used cylinders, removing cylinder j turns residuals r into
    r - P e_j r_j / P_jj and P into P - P e_j e_j^T P / P_jj, and j's deleted residual
    (measured minus predicted from the others) is r_j / P_jj. On the window's mean these are
    the mean of the j-less refits of its messages, to first order (one P for all, see
    _WINDOW_SPAN_M), without a Gauss-Newton fit; only the reported pose is refitted (this
    message without the isolated cylinder). Returns (fit to report, Fault, steps).
    """
    settings = problem.settings
    statistic, threshold = fit.statistic, fit.threshold
    suffix = f' (mean of the last {count} messages)'
    steps = 0

    def not_isolated(reason):
        return fit, Fault(False, None, None, statistic, threshold, None, reason + suffix,
                          count), steps

    if not settings.isolate:
        return not_isolated('inconsistent strokes (isolation off)')
    if fit.redundancy < 2:
        return not_isolated(f'inconsistent strokes; redundancy {fit.redundancy} is too low to '
                            'isolate a cylinder')
    used = np.ones(problem.n, dtype=bool) if fit.used is None else fit.used
    js = fit.jc[select]
    proj = -js.T.dot(np.linalg.inv(fit.gram[np.ix_(select, select)]).dot(js))
    proj[np.diag_indices_from(proj)] += 1.0
    share = np.diagonal(proj)
    if w is None:
        with np.errstate(invalid='ignore', divide='ignore'):
            w = mean / (sigma * np.sqrt(share))
        w[~used | ~(share > _MIN_REDUNDANCY_SHARE)] = np.nan
    a = np.where(np.isnan(w), -1.0, np.abs(w))
    first, second = np.argsort(-a, kind='stable')[:2].tolist()
    m = int(np.count_nonzero(used))
    redundancy = fit.redundancy - 1
    limit = _threshold(settings.detector, settings.alpha, redundancy, m - 1)
    outcomes = []
    for suspect in (first, second):
        pjj = float(share[suspect])
        if not (a[suspect] >= 0.0 and pjj > _MIN_REDUNDANCY_SHARE):
            outcomes.append(None)           # untested: the only cylinder that sees a DOF
            continue
        col = proj[:, suspect]
        keep = used.copy()
        keep[suspect] = False
        rest = mean - col * (mean[suspect] / pjj)
        if settings.detector == 'chi2':
            ru = rest[keep]
            value = float(ru.dot(ru)) / sigma ** 2
        else:
            share2 = share - col * col / pjj
            ok = keep & (share2 > _MIN_REDUNDANCY_SHARE)
            value = float(np.max(np.abs(rest[ok]) / (sigma * np.sqrt(share2[ok])))) \
                if ok.any() else 0.0
        outcomes.append((keep, value, float(mean[suspect]) / pjj))
    best, runner = outcomes
    if best is None:
        return not_isolated(f'inconsistent strokes; the refit without cylinder {first + 1} '
                            'fails')
    if not best[1] <= limit:
        return not_isolated(f'inconsistent strokes, still inconsistent without cylinder '
                            f'{first + 1} (largest normalised residual {a[first]:.3g}): '
                            'more than one fault?')
    if runner is not None and runner[1] <= limit:
        return not_isolated(f'inconsistent strokes; removing cylinder {first + 1} or '
                            f'{second + 1} each makes them consistent: not isolated')
    keep, value, bias = best
    try:
        refit = _fit_one(problem, meas, keep, prior_p, prior_r, fit.coords, select,
                         settings.max_iterations)
    except ForwardKinematicsError:
        return not_isolated(f'inconsistent strokes; the refit without cylinder {first + 1} '
                            'fails')
    steps += refit.steps
    refit.redundancy, refit.statistic, refit.threshold, refit.w = redundancy, value, limit, None
    reason = (f'cylinder {first + 1} faulty: reads {1000 * bias:+.3f} mm against the other '
              f'{m - 1} over the last {count} messages (normalised residual {w[first]:+.3g})')
    return refit, Fault(True, first + 1, bias, statistic, threshold, float(w[first]), reason,
                        count), steps


def _start(prior_p, prior_r, initial_p, initial_r, select):
    """Start coordinates: zero (the prior), with the estimated ones moved to the initial pose."""
    if initial_p is None:
        return [0.0] * 6
    coords = (initial_p - prior_p).tolist() + _log_one(initial_r.dot(prior_r.T))
    return [c if s else 0.0 for c, s in zip(coords, select.tolist())]


def forward(machine, strokes, prior_position=None, prior_orientation=None, *, valid=None,
            initial_position=None, initial_orientation=None, settings=None, **options):
    """Estimate the pose of {B} in {A} from measured strokes, and test them for faults.

    Parameters
    ----------
    machine : Machine
    strokes : array-like, shape (n,)
        Measured strokes (m), cylinder order.
    prior_position : array-like, shape (3,), optional
        Prior shield origin in {A} (m), a guidance pose or the previous estimate; the DOFs the
        strokes do not observe are taken from it. Default: the retracted position.
    prior_orientation : array-like, shape (4,) or (3, 3), optional
        Prior ``ring_R_shield``, quaternion (x, y, z, w) or matrix; default identity.
    valid : array-like of bool, shape (n,), optional
        Cylinders whose stroke may be used (an invalid one's stroke may be NaN).
    initial_position, initial_orientation : optional
        Warm start of the estimated DOFs (e.g. the previous estimate when the prior is a
        guidance pose); default the prior.
    settings : ForwardSettings, optional
    **options
        Fields of :class:`ForwardSettings` (e.g. ``sigma_m=2e-4, alpha=1e-4``), overriding
        ``settings``.

    Returns
    -------
    ForwardResult

    Raises
    ------
    ForwardKinematicsError
        Fewer than 3 valid cylinders, a non-finite or out-of-range stroke, a bad prior or
        setting, or no convergence within ``max_iterations``.

    Examples
    --------
    >>> import numpy as np
    >>> from shield_ik_core import default_machine, forward, strokes
    >>> m = default_machine()
    >>> pose = m.retracted_position() + [0.8, 0.0, 0.0]
    >>> est = forward(m, strokes(m, pose, [0, 0, 0.001, 1]), prior_position=pose)
    >>> est.estimated_dofs, est.fault, bool(np.allclose(est.position, pose, atol=1e-12))
    (('x', 'pitch', 'yaw'), None, True)
    """
    settings = _settings(settings, options)
    if settings.window != 1:
        raise ForwardKinematicsError(f'window = {settings.window}: forward tests one message; '
                                     'use ForwardEstimator for a stream, or forward_batch with '
                                     'strokes (N, k, n)')
    problem = _Problem(machine, settings)
    meas, mask = _check_strokes(problem, strokes, valid)
    if meas.ndim != 1:
        raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected '
                                     f'({machine.cylinder_count},); forward_batch takes (N, n)')
    prior_p, prior_r = _check_pose(machine, prior_position, prior_orientation, 'prior')
    if (initial_position is None) != (initial_orientation is None):
        raise ForwardKinematicsError('initial_position and initial_orientation: give both or '
                                     'neither')
    init_p = init_r = None
    if initial_position is not None:
        init_p, init_r = _check_pose(machine, initial_position, initial_orientation, 'initial')
    return _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r, None)


def _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r, decision):
    if decision is None:
        p0, r0 = (prior_p, prior_r) if init_p is None else (init_p, init_r)
        sol = solve(problem.machine, p0, r0)
        jt = sol.jacobian.T * mask
        select, singular = _decide(jt.dot(jt.T), problem.scale, problem.settings)
    else:
        select, singular = decision
    coords = _start(prior_p, prior_r, init_p, init_r, select)
    return _estimate_one(problem, meas, mask, prior_p, prior_r, coords, select, singular)


# --------------------------------------------------------------------------- estimator
class ForwardEstimator:
    """Forward kinematics for a node: one :meth:`update` per measurement message.

    Warm-starts from its previous estimate; the DOFs the strokes do not observe come from the
    prior given to :meth:`update` (the guidance pose), or else stay at the previous estimate.
    The observed-DOF decision is kept while the valid cylinders stay the same and the pose
    moves less than 5 cm (or 1 degree), so a steady stream costs one Gauss-Newton fit.

    With ``settings.window`` = k > 1 the fault test runs on the mean residual vector of the
    last k messages (each fitted on all valid cylinders), at noise sigma / sqrt(k) and the
    same thresholds; isolation and the reported bias come from that mean. It assumes a bias
    constant over the window and sensor noise independent from message to message; a bias
    reaches its full weight k messages after its onset, and stays in the test for k - 1
    messages after it ends. The window restarts when the valid cylinders (or the estimated
    DOFs) change and drops messages fitted more than 5 cm (or about 1 deg) from the newest;
    a message after a restart is tested alone, exactly as with ``window`` = 1. The pose
    is always this message's (refitted without an isolated cylinder).

    Parameters
    ----------
    machine : Machine
    settings : ForwardSettings, optional
    initial_position, initial_orientation : optional
        Start (and prior) before the first estimate; default the retracted pose.

    Examples
    --------
    >>> from shield_ik_core import default_machine, ForwardEstimator, strokes
    >>> m = default_machine()
    >>> estimator = ForwardEstimator(m)
    >>> pose = m.retracted_position() + [0.5, 0, 0]
    >>> estimator.update(strokes(m, pose, [0, 0, 0, 1])).fault is None
    True
    """

    def __init__(self, machine, settings=None, initial_position=None, initial_orientation=None):
        self._problem = _Problem(machine, _settings(settings, {}))
        self._position, self._rotation = _check_pose(machine, initial_position,
                                                     initial_orientation, 'initial')
        self.last = None
        self._decision = None
        window = self._problem.settings.window
        self._window = _Window(window) if window > 1 else None

    @property
    def settings(self):
        """The :class:`ForwardSettings` in force."""
        return self._problem.settings

    @property
    def machine(self):
        return self._problem.machine

    @property
    def pose(self):
        """(position (3,), rotation (3, 3)) of the latest estimate, or the initial pose."""
        return self._position, self._rotation

    def reset(self, position=None, orientation=None):
        """Forget the previous estimate; start again from this pose (default retracted)."""
        self.__init__(self.machine, self.settings, position, orientation)

    def update(self, strokes, valid=None, prior_position=None, prior_orientation=None):
        """Estimate from one set of measured strokes (n,); see :func:`forward`.

        On an error (:class:`ForwardKinematicsError`) the previous estimate is kept.
        """
        problem = self._problem
        machine = problem.machine
        meas, mask = _check_strokes(problem, strokes, valid)
        if meas.ndim != 1:
            raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected '
                                         f'({machine.cylinder_count},)')
        if prior_position is None and prior_orientation is None:
            prior_p, prior_r, init_p, init_r = self._position, self._rotation, None, None
        else:
            prior_p, prior_r = _check_pose(machine, prior_position, prior_orientation, 'prior')
            init_p, init_r = self._position, self._rotation
        decision = self._decision
        here = self._position if init_p is None else init_p
        key = mask.tobytes()
        if decision is not None:
            mask0, p0, r0, select, singular = decision
            moved = _distance(p0, r0, here, self._rotation, problem.length)
            if moved > _REDECIDE_M or mask0 != key:
                decision = None
        if decision is None:
            sol = solve(machine, here, self._rotation)
            jt = sol.jacobian.T * mask
            select, singular = _decide(jt.dot(jt.T), problem.scale, problem.settings)
            self._decision = (key, here, self._rotation, select, singular)
        else:
            select, singular = decision[3], decision[4]
        if self._window is None:
            result = _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r,
                                  (select, singular))
        else:
            result = _estimate_windowed(problem, self._window, key + select.tobytes(), meas,
                                        mask, prior_p, prior_r,
                                        _start(prior_p, prior_r, init_p, init_r, select),
                                        select, singular)
        self._position, self._rotation = result.position, result.rotation
        self.last = result
        return result


# --------------------------------------------------------------------------- batch
def _fit_batch(problem, meas, used, prior_p, prior_r, coords, select, max_iterations):
    """Vectorised :func:`_fit_one` over N samples (arrays with a leading N).

    Returns (coords (N, 6), residuals (N, n), gram (N, 6, 6), coordinate Jacobian (N, n, 6),
    steps (N,), converged (N,)). A sample that reaches the iteration limit is not converged.
    """
    machine = problem.machine
    count = len(meas)
    length = problem.length
    sel_f = select.astype(float)
    pin = sel_f[:, :, None] * sel_f[:, None, :]
    free = (1.0 - sel_f)[:, :, None] * np.eye(6)
    used_f = used.astype(float)
    x = coords.copy()
    r = np.empty_like(meas)
    gram = np.empty((count, 6, 6))
    jac = np.empty((count, problem.n, 6))
    steps = np.zeros(count, dtype=int)
    converged = np.zeros(count, dtype=bool)
    active = np.arange(count)
    while active.size:
        xa = x[active]
        sol = solve(machine, prior_p[active] + xa[:, :3],
                    rotation_exp(xa[:, 3:]) @ prior_r[active])
        j = sol.jacobian.copy()
        j[..., 3:] = j[..., 3:] @ _left_jacobian_batch(xa[:, 3:])
        ra = meas[active] - sol.strokes
        jw = j * used_f[active, :, None]
        g = np.matmul(jw.transpose(0, 2, 1), j)
        rhs = np.einsum('kni,kn->ki', jw, ra) * sel_f[active]
        # Coordinates not estimated: identity rows and columns, zero right-hand side.
        step = np.linalg.solve(g * pin[active] + free[active], rhs[..., None])[..., 0]
        steps[active] += 1
        size = np.maximum(np.linalg.norm(step[:, :3], axis=1),
                          length * np.linalg.norm(step[:, 3:], axis=1))
        x[active] = xa + step
        done = size <= _FINAL_STEP_M
        stop = done | (steps[active] >= max_iterations)
        finished = active[stop]
        converged[finished] = done[stop]
        r[finished] = ra[stop] - np.einsum('kni,ki->kn', j[stop], step[stop])
        gram[finished] = g[stop]
        jac[finished] = j[stop]
        active = active[~stop]
    return x, r, gram, jac, steps, converged


def _test_batch(problem, r, used, gram, jac, select, sigma=None):
    """Vectorised :func:`_test`: (statistic, threshold, redundancy, w (N, n)).

    ``sigma``: the noise of ``r`` (m), default the sensors' (a window's mean has less).
    """
    settings = problem.settings
    sigma = settings.sigma_m if sigma is None else sigma
    m = np.count_nonzero(used, axis=1)
    redundancy = m - np.count_nonzero(select, axis=1)
    threshold = np.array([_threshold(settings.detector, settings.alpha, int(k), int(c))
                          for k, c in zip(redundancy, m)]) if len(r) else np.empty(0)
    w = _normalised_batch(gram, select, jac, r, used, sigma)
    if settings.detector == 'chi2':
        statistic = np.sum(np.where(used, r, 0.0) ** 2, axis=1) / sigma ** 2
    else:
        statistic = np.max(np.where(np.isnan(w), 0.0, np.abs(w)), axis=1)
    statistic = np.where(redundancy >= 1, statistic, 0.0)
    return statistic, threshold, redundancy, w


def _normalised_batch(gram, select, jac, r, used, sigma):
    sel_f = select.astype(float)
    gp = gram * (sel_f[:, :, None] * sel_f[:, None, :]) + (1.0 - sel_f)[:, :, None] * np.eye(6)
    js = jac * sel_f[:, None, :]                          # (N, n, 6)
    inv = np.linalg.inv(gp)
    h = np.einsum('kni,kij,knj->kn', js, inv, js)
    share = 1.0 - h
    with np.errstate(invalid='ignore', divide='ignore'):
        w = r / (sigma * np.sqrt(share))
    w[~used | ~(share > _MIN_REDUNDANCY_SHARE)] = np.nan
    return w


def forward_batch(machine, strokes, prior_position=None, prior_orientation=None, *, valid=None,
                  settings=None, **options):
    """:func:`forward` for N samples at once (vectorised; the same algorithm and results).

    The samples are independent. A sample is one message (strokes (N, n)), or a window of k
    consecutive messages of one stream (strokes (N, k, n), oldest first, the same valid
    cylinders): each is fitted, and the window's mean residual is tested and isolated as
    :class:`ForwardEstimator` does with ``window`` = k; the pose is the last message's.
    ``settings.window`` must then be 1 or k, and is not used for strokes (N, n) (a sliding
    window over a stream is :class:`ForwardEstimator`'s).

    Parameters
    ----------
    machine : Machine
    strokes : array-like, shape (N, n) or (N, k, n)
        Measured strokes (m); NaN allowed where ``valid`` is False.
    prior_position : array-like, shape (3,), (N, 3) or (N, k, 3), optional
    prior_orientation : array-like, shape (4,), (N, 4), (N, k, 4), (3, 3), (N, 3, 3) or
        (N, k, 3, 3), optional
    valid : array-like of bool, shape (n,) or (N, n), or the strokes' shape, optional
    settings, **options : as in :func:`forward`

    Returns
    -------
    ForwardBatchResult
        A sample that does not converge is flagged (``converged`` False), not raised.

    Raises
    ------
    ForwardKinematicsError
        Bad input (naming the sample and cylinder) or setting.
    """
    settings = _settings(settings, options)
    problem = _Problem(machine, settings)
    meas, mask = _check_strokes(problem, strokes, valid)
    if meas.ndim not in (2, 3) or 0 in meas.shape:
        raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected (N, '
                                     f'{machine.cylinder_count}) or (N, k, '
                                     f'{machine.cylinder_count}) with N, k >= 1')
    count = len(meas)
    window = meas.shape[1] if meas.ndim == 3 else None
    if window is not None and settings.window not in (1, window):
        raise ForwardKinematicsError(f'window = {settings.window}: the strokes hold windows of '
                                     f'{window} messages')
    if window is None and settings.window != 1:
        raise ForwardKinematicsError(f'window = {settings.window}: forward_batch tests each row '
                                     'alone; give windows as strokes (N, k, n), or use '
                                     'ForwardEstimator for a stream')
    prior_p, prior_r = _check_pose(machine, prior_position, prior_orientation, 'prior', count)
    shape = (count,) if window is None else (count, window)
    if window is not None:
        # One prior per window, or one per message.
        prior_p = prior_p[:, None] if prior_p.ndim == 2 else prior_p
        prior_r = prior_r[:, None] if prior_r.ndim == 3 else prior_r
    try:
        prior_p = np.broadcast_to(prior_p, shape + (3,)).copy()
        prior_r = np.broadcast_to(prior_r, shape + (3, 3)).copy()
    except ValueError:
        raise ForwardKinematicsError(f'prior pose of shape {np.shape(prior_position)} / '
                                     f'{np.shape(prior_orientation)} does not match '
                                     f'{" x ".join(map(str, shape))} samples') from None
    if window is not None and window > 1:
        return _forward_batch_windows(problem, meas, mask, prior_p, prior_r)
    if window is not None:            # windows of one message: the single-message batch
        meas, mask, prior_p, prior_r = meas[:, 0], mask[:, 0], prior_p[:, 0], prior_r[:, 0]
    # Decide the DOFs per sample at the prior pose.
    if settings.estimated_dofs is not None:
        select = np.broadcast_to(_decide(None, None, settings)[0], (count, 6)).copy()
    else:
        sol = solve(machine, prior_p, prior_r)
        jw = sol.jacobian * mask[..., None]
        select = _decide_batch(np.matmul(jw.transpose(0, 2, 1), jw), problem)
    x, r, gram, jac, steps, converged = _fit_batch(
        problem, meas, mask, prior_p, prior_r, np.zeros((count, 6)), select,
        settings.max_iterations)
    statistic, threshold, redundancy, w = _test_batch(problem, r, mask, gram, jac, select)
    detection = statistic.copy()
    used = mask.copy()
    detected = statistic > threshold
    isolated = np.zeros(count, dtype=bool)
    cylinder = np.zeros(count, dtype=int)
    bias = np.full(count, np.nan)
    candidates = np.flatnonzero(detected & (redundancy >= 2) & converged) \
        if settings.isolate else np.empty(0, dtype=int)
    if candidates.size:
        a = np.where(np.isnan(w[candidates]), -1.0, np.abs(w[candidates]))
        order = np.argsort(-a, axis=1, kind='stable')
        first, second = order[:, 0], order[:, 1]
        sel = select[candidates]
        refits = []
        for suspect in (first, second):
            keep = mask[candidates].copy()
            keep[np.arange(candidates.size), suspect] = False
            fit = _fit_batch(problem, meas[candidates], keep, prior_p[candidates],
                             prior_r[candidates], x[candidates], sel, settings.max_iterations)
            s2, t2, red2, _ = _test_batch(problem, fit[1], keep, fit[2], fit[3], sel)
            # The refit must still determine every estimated DOF.
            sub = fit[2] * (sel[:, :, None] & sel[:, None, :]) + (~sel)[:, :, None] * np.eye(6)
            full_rank = np.linalg.matrix_rank(sub) == 6
            ok = (s2 <= t2) & fit[5] & full_rank
            refits.append((fit, keep, s2, t2, red2, ok))
            steps[candidates] += fit[4]
        (fit, keep, s2, t2, red2, ok), runner = refits
        win = ok & ~runner[5]
        k = candidates[win]
        x[k], r[k], gram[k], jac[k] = (v[win] for v in fit[:4])
        used[k] = keep[win]
        statistic[k], threshold[k], redundancy[k] = s2[win], t2[win], red2[win]
        isolated[k] = True
        cylinder[k] = first[win] + 1
        bias[k] = r[k, first[win]]
    residuals = np.where(mask, r, np.nan)
    positions = prior_p + x[:, :3]
    rotations = rotation_exp(x[:, 3:]) @ prior_r
    return ForwardBatchResult(positions, rotations, select, residuals, used, redundancy,
                              statistic, threshold, detected, isolated, cylinder, bias,
                              detection, steps, converged, settings.sigma_m, gram,
                              problem.prior_variances, x)


def _forward_batch_windows(problem, meas, mask, prior_p, prior_r):
    """:func:`forward_batch` of N windows of k > 1 messages: strokes (N, k, n).

    Every message is fitted; each window's mean residual is tested with the last message's
    projector at sigma / sqrt(k), and isolated by the deletion identities of
    :func:`_isolate_window`; the last message is refitted without an isolated cylinder.
    """
    settings = problem.settings
    count, k, n = meas.shape
    flat = count * k
    used = mask[:, -1]
    if settings.estimated_dofs is not None:
        select = np.broadcast_to(_decide(None, None, settings)[0], (count, 6)).copy()
    else:
        sol = solve(problem.machine, prior_p[:, -1], prior_r[:, -1])
        jw = sol.jacobian * used[..., None]
        select = _decide_batch(np.matmul(jw.transpose(0, 2, 1), jw), problem)
    x, r, gram, jac, steps, converged = _fit_batch(
        problem, meas.reshape(flat, n), mask.reshape(flat, n), prior_p.reshape(flat, 3),
        prior_r.reshape(flat, 3, 3), np.zeros((flat, 6)), np.repeat(select, k, axis=0),
        settings.max_iterations)
    mean = r.reshape(count, k, n).mean(axis=1)
    x = x.reshape(count, k, 6)[:, -1].copy()
    r = r.reshape(count, k, n)[:, -1].copy()
    gram = gram.reshape(count, k, 6, 6)[:, -1].copy()
    jac = jac.reshape(count, k, n, 6)[:, -1].copy()
    steps = steps.reshape(count, k).sum(axis=1)
    converged = converged.reshape(count, k).all(axis=1)
    sigma = settings.sigma_m / math.sqrt(k)
    statistic, threshold, redundancy, w = _test_batch(problem, mean, used, gram, jac, select,
                                                      sigma)
    detection = statistic.copy()
    final_used = used.copy()
    detected = statistic > threshold
    isolated = np.zeros(count, dtype=bool)
    cylinder = np.zeros(count, dtype=int)
    bias = np.full(count, np.nan)
    candidates = np.flatnonzero(detected & (redundancy >= 2) & converged) \
        if settings.isolate else np.empty(0, dtype=int)
    if candidates.size:
        c = candidates
        rows = np.arange(c.size)
        sel_f = select[c].astype(float)
        gp = gram[c] * (sel_f[:, :, None] * sel_f[:, None, :]) \
            + (1.0 - sel_f)[:, :, None] * np.eye(6)
        js = jac[c] * sel_f[:, None, :]
        proj = np.eye(n) - np.einsum('kni,kij,kmj->knm', js, np.linalg.inv(gp), js)
        share = np.diagonal(proj, axis1=1, axis2=2)
        a = np.where(np.isnan(w[c]), -1.0, np.abs(w[c]))
        order = np.argsort(-a, axis=1, kind='stable')
        mc, uc = mean[c], used[c]
        limit = np.array([_threshold(settings.detector, settings.alpha, int(red) - 1, int(m) - 1)
                          for red, m in zip(redundancy[c], np.count_nonzero(uc, axis=1))])
        outcomes = []
        for suspect in (order[:, 0], order[:, 1]):
            pjj = share[rows, suspect]
            removable = (a[rows, suspect] >= 0.0) & (pjj > _MIN_REDUNDANCY_SHARE)
            pjj = np.where(removable, pjj, 1.0)
            col = proj[rows, :, suspect]
            rest = mc - col * (mc[rows, suspect] / pjj)[:, None]
            keep = uc.copy()
            keep[rows, suspect] = False
            if settings.detector == 'chi2':
                value = np.sum(np.where(keep, rest, 0.0) ** 2, axis=1) / sigma ** 2
            else:
                share2 = share - col * col / pjj[:, None]
                ok = keep & (share2 > _MIN_REDUNDANCY_SHARE)
                value = np.max(np.where(ok, np.abs(rest), 0.0)
                               / (sigma * np.sqrt(np.where(ok, share2, 1.0))), axis=1)
            outcomes.append((keep, value, removable & (value <= limit),
                             mc[rows, suspect] / pjj))
        (keep, value, ok, estimate), runner = outcomes
        win = ok & ~runner[2]
        kk = c[win]
        if kk.size:
            fit = _fit_batch(problem, meas[kk, -1], keep[win], prior_p[kk, -1], prior_r[kk, -1],
                             x[kk], select[kk], settings.max_iterations)
            x[kk], r[kk], gram[kk], jac[kk] = fit[:4]
            steps[kk] += fit[4]
            converged[kk] &= fit[5]
            final_used[kk] = keep[win]
            statistic[kk], threshold[kk] = value[win], limit[win]
            redundancy[kk] -= 1
            isolated[kk] = True
            cylinder[kk] = order[win, 0] + 1
            bias[kk] = estimate[win]
    residuals = np.where(used, r, np.nan)
    positions = prior_p[:, -1] + x[:, :3]
    rotations = rotation_exp(x[:, 3:]) @ prior_r[:, -1]
    return ForwardBatchResult(positions, rotations, select, residuals, final_used, redundancy,
                              statistic, threshold, detected, isolated, cylinder, bias,
                              detection, steps, converged, settings.sigma_m, gram,
                              problem.prior_variances, x, k)


def _decide_batch(grams, problem):
    """Vectorised :func:`_decide` (select (N, 6)); the exact routine where DOFs mix."""
    inv = 1.0 / problem.scale
    values, vectors = np.linalg.eigh(grams * np.outer(inv, inv))
    singular = np.sqrt(np.maximum(values, 0.0))
    strong = singular >= problem.settings.min_singular_ratio * singular[:, -1:]
    k = np.count_nonzero(strong, axis=1)
    leverage = np.sum(vectors ** 2 * strong[:, None, :], axis=2)
    order = np.argsort(-leverage, axis=1, kind='stable')
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(6)[None, :], axis=1)
    select = rank < k[:, None]
    lowest = np.min(np.where(select, leverage, np.inf), axis=1)
    for i in np.flatnonzero((k < 6) & (lowest < 0.99)):
        select[i] = _decide(grams[i], problem.scale, problem.settings)[0]
    return select
