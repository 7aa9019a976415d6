"""One message: :func:`forward`, and :class:`ForwardEstimator` for a stream of them."""

import math

from ..kinematics import solve
from ..motion import rotation_log
from .fault import check_message
from .fit import fit_one
from .problem import (check_pose, check_strokes, decide_dofs, Problem, REDECIDE_M,
                      resolve_settings)
from .results import make_result
from .settings import ForwardKinematicsError
from .window import estimate_windowed, pose_distance, Window

__all__ = ['forward', 'ForwardEstimator']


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
    settings = resolve_settings(settings, options)
    if settings.window != 1:
        raise ForwardKinematicsError(f'window = {settings.window}: forward tests one message; '
                                     'use ForwardEstimator for a stream, or forward_batch with '
                                     'strokes (N, k, n)')
    problem = Problem(machine, settings)
    meas, mask = check_strokes(problem, strokes, valid)
    if meas.ndim != 1:
        raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected '
                                     f'({machine.cylinder_count},); forward_batch takes (N, n)')
    prior_p, prior_r = check_pose(machine, prior_position, prior_orientation, 'prior')
    if (initial_position is None) != (initial_orientation is None):
        raise ForwardKinematicsError('initial_position and initial_orientation: give both or '
                                     'neither')
    init_p = init_r = None
    if initial_position is not None:
        init_p, init_r = check_pose(machine, initial_position, initial_orientation, 'initial')
    return _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r, None)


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


def _start(prior_p, prior_r, initial_p, initial_r, select):
    """Start coordinates: zero (the prior), with the estimated ones moved to the initial pose."""
    if initial_p is None:
        return [0.0] * 6
    coords = (initial_p - prior_p).tolist() + _log_one(initial_r.dot(prior_r.T))
    return [c if s else 0.0 for c, s in zip(coords, select.tolist())]


def _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r, decision):
    if decision is None:
        p0, r0 = (prior_p, prior_r) if init_p is None else (init_p, init_r)
        sol = solve(problem.machine, p0, r0)
        jt = sol.jacobian.T * mask
        select, singular = decide_dofs(jt.dot(jt.T), problem.scale, problem.settings)
    else:
        select, singular = decision
    coords = _start(prior_p, prior_r, init_p, init_r, select)
    used = None if (mask is problem.all_valid or mask.all()) else mask
    fit = fit_one(problem, meas, used, prior_p, prior_r, coords, select,
                  problem.settings.max_iterations)
    fit, fault, steps = check_message(problem, meas, fit, prior_p, prior_r, select)
    return make_result(problem, fit, fault, steps, mask, used, select, singular)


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
        self._problem = Problem(machine, resolve_settings(settings, {}))
        self._position, self._rotation = check_pose(machine, initial_position,
                                                    initial_orientation, 'initial')
        self.last = None
        self._decision = None
        window = self._problem.settings.window
        self._window = Window(window) if window > 1 else None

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
        meas, mask = check_strokes(problem, strokes, valid)
        if meas.ndim != 1:
            raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected '
                                         f'({machine.cylinder_count},)')
        if prior_position is None and prior_orientation is None:
            prior_p, prior_r, init_p, init_r = self._position, self._rotation, None, None
        else:
            prior_p, prior_r = check_pose(machine, prior_position, prior_orientation, 'prior')
            init_p, init_r = self._position, self._rotation
        decision = self._decision
        here = self._position if init_p is None else init_p
        key = mask.tobytes()
        if decision is not None:
            mask0, p0, r0, select, singular = decision
            moved = pose_distance(p0, r0, here, self._rotation, problem.length)
            if moved > REDECIDE_M or mask0 != key:
                decision = None
        if decision is None:
            sol = solve(machine, here, self._rotation)
            jt = sol.jacobian.T * mask
            select, singular = decide_dofs(jt.dot(jt.T), problem.scale, problem.settings)
            self._decision = (key, here, self._rotation, select, singular)
        else:
            select, singular = decision[3], decision[4]
        if self._window is None:
            result = _forward_one(problem, meas, mask, prior_p, prior_r, init_p, init_r,
                                  (select, singular))
        else:
            result = estimate_windowed(problem, self._window, key + select.tobytes(), meas,
                                       mask, prior_p, prior_r,
                                       _start(prior_p, prior_r, init_p, init_r, select),
                                       select, singular)
        self._position, self._rotation = result.position, result.rotation
        self.last = result
        return result
