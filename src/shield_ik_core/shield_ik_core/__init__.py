"""shield_ik_core: exact inverse kinematics of a shield machine's thrust mechanism.

Pure Python + numpy, no ROS. Frames and conventions: docs/conventions.md. Equation numbers refer
to "Kinematic Analysis and Virtual Prototype Simulation of the Thrust Mechanism for Shield
Machine" (Applied Sciences, 2022).
"""

from .config import (default_config_path, default_machine, hold_settings_from_parameters,
                     load_machine, load_parameters, machine_from_parameters, MACHINE_PARAMETERS,
                     NODE_NAME, ring_from_parameters, tail_clearance_from_parameters)
from .forward import (chi_square_quantile, chi_square_survival, DOF_NAMES, Fault, forward,
                      forward_batch, ForwardBatchResult, ForwardEstimator,
                      ForwardKinematicsError, ForwardResult, ForwardSettings)
from .kinematics import (as_rotation, IKSolution, paper_stroke_accelerations, ring_from_shield,
                         solve, solve_ahead, strokes, tail_gaps, Violation)
from .machine import ConfigError, Machine, TailClearance
from .motion import (derivatives_from_samples, extrapolate, rotation_exp, rotation_log, Target,
                     twist_from_poses)
from .rings import attached_machine, contact_strokes, key_position, next_ring_pose, Ring
from .statics import hold_check, HoldCheck, HoldSettings, shield_wrench
from .stream import (consistency_tolerances, SetpointGenerator, StreamLimits, StreamMode,
                     StreamSample, stream_violations, time_scale, TIME_SCALE_MARGIN)
from .trajectories import paper_trajectory, steering_manoeuvre, Trajectory, trajectory_from_samples
from .trajectory_csv import load_trajectory_csv, read_trajectory_csv, write_trajectory_csv
from .rotations import (angular_acceleration_from_euler, angular_velocity_from_euler_rates,
                        check_quaternion, euler_accelerations_from_angular, euler_rate_matrix,
                        euler_rate_matrix_derivative, euler_rates_from_angular_velocity,
                        euler_zyx_from_matrix, GimbalLockError, inverse_euler_rate_matrix,
                        matrix_from_euler_zyx, matrix_from_quaternion, quaternion_from_matrix,
                        QuaternionError)

__version__ = '0.1.0'

__all__ = [
    'angular_acceleration_from_euler', 'angular_velocity_from_euler_rates', 'as_rotation',
    'check_quaternion', 'ConfigError', 'default_config_path', 'default_machine',
    'euler_accelerations_from_angular', 'euler_rate_matrix', 'euler_rate_matrix_derivative',
    'euler_rates_from_angular_velocity', 'euler_zyx_from_matrix', 'GimbalLockError',
    'IKSolution', 'inverse_euler_rate_matrix', 'load_machine', 'load_parameters', 'Machine',
    'MACHINE_PARAMETERS', 'machine_from_parameters', 'matrix_from_euler_zyx',
    'matrix_from_quaternion', 'NODE_NAME', 'paper_stroke_accelerations', 'quaternion_from_matrix',
    'QuaternionError', 'ring_from_shield', 'solve', 'solve_ahead', 'strokes', 'Violation',
    'derivatives_from_samples', 'extrapolate', 'rotation_exp', 'rotation_log', 'Target',
    'twist_from_poses', 'paper_trajectory', 'steering_manoeuvre', 'Trajectory',
    'trajectory_from_samples', 'load_trajectory_csv', 'read_trajectory_csv',
    'write_trajectory_csv',
    'chi_square_quantile', 'chi_square_survival', 'DOF_NAMES', 'Fault', 'forward',
    'forward_batch', 'ForwardBatchResult', 'ForwardEstimator', 'ForwardKinematicsError',
    'ForwardResult', 'ForwardSettings',
    'consistency_tolerances', 'SetpointGenerator', 'StreamLimits', 'StreamMode', 'StreamSample',
    'stream_violations', 'time_scale', 'TIME_SCALE_MARGIN',
    'hold_check', 'HoldCheck', 'HoldSettings', 'hold_settings_from_parameters', 'shield_wrench',
    'attached_machine', 'contact_strokes', 'key_position', 'next_ring_pose', 'Ring',
    'ring_from_parameters',
    'TailClearance', 'tail_clearance_from_parameters', 'tail_gaps',
]
