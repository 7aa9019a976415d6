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

# Modules by concern, each importing only those above it: settings (names, errors, settings),
# stats (chi-square), problem (input checks, DOF decision), fit (Gauss-Newton), results,
# fault (test and isolation), window, estimator (forward, ForwardEstimator), batch.
from .batch import forward_batch
from .estimator import forward, ForwardEstimator
from .results import Fault, ForwardBatchResult, ForwardResult
from .settings import DETECTORS, DOF_NAMES, ForwardKinematicsError, ForwardSettings
from .stats import chi_square_quantile, chi_square_survival

__all__ = ['DOF_NAMES', 'DETECTORS', 'ForwardKinematicsError', 'ForwardSettings', 'Fault',
           'ForwardResult', 'ForwardBatchResult', 'ForwardEstimator', 'forward',
           'forward_batch', 'chi_square_survival', 'chi_square_quantile']
