"""Steering: the correction curve that brings the shield back onto the designed tunnel axis.

Planned in DTA-relative coordinates (docs/steering.md): per plane, the offset of the shield's
origin from the DTA as a function of chainage (:mod:`.offset`; both planes share one 3-D
curvature budget, :mod:`.planes`), so that the DTA's own curves add exactly. :mod:`.curve`
turns it into the shield's path in the tunnel frame, with exact twist and accel at the advance
speed; :mod:`.pushes` splits it into pushes (one ring each), gives the IK targets in each
ring's frame and checks them against the machine's limits. :mod:`.optimum` is the reference
LP the planner is measured against. Parameters: :data:`STEERING_PARAMETERS`.
"""

from .curve import CorrectionCurve, CurveSamples, plan_correction, start_state, StartState
from .errors import SteeringError
from .offset import effective_curvature, OffsetPlan, plan_offset
from .optimum import grid_optimum, GridOptimum
from .planes import plan_planes, PlanePlans
from .pushes import BUILD_CLEARANCE_M, plan_pushes, PushPlan
from .settings import STEERING_ASSUMPTIONS, STEERING_PARAMETERS, SteeringSettings

__all__ = ['BUILD_CLEARANCE_M', 'CorrectionCurve', 'CurveSamples', 'effective_curvature',
           'grid_optimum', 'GridOptimum', 'OffsetPlan', 'plan_correction', 'plan_offset',
           'plan_planes', 'plan_pushes', 'PlanePlans', 'PushPlan', 'start_state', 'StartState',
           'STEERING_ASSUMPTIONS', 'STEERING_PARAMETERS', 'SteeringError',
           'SteeringSettings']
