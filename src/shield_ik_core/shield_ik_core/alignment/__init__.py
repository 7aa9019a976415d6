"""The designed tunnel axis (DTA) and the shield's deviation from it (docs/alignment.md).

* :func:`load_alignment` reads a LandXML 1.2 ``Alignment`` (:func:`read_landxml`: lines,
  circular arcs and clothoids in plan, PVIs with parabolic and circular vertical curves in
  profile, evaluated exactly from the element formulas) or a ``chainage,x,y,z`` table
  (:func:`read_alignment_csv`: cubic splines through the rows).
* :class:`Alignment`: position, tangent, heading, grade and curvatures at any chainage, the DTA
  frame, :meth:`~Alignment.locate` (foot of the perpendicular in plan) and
  :meth:`~Alignment.deviation` of points.
* :func:`shield_deviation` (front and rear deviations, trends, attitude relative to the DTA) and
  its inverse :func:`shield_pose_from_deviation`.

Frame ``tunnel``: x east, y north, z up (m). Errors: :class:`AlignmentError` (a ValueError),
one line naming the file, line and element, or the value and its range.
"""

from .axis import Alignment, AxisState, azimuth_deg_from_heading, CHAINAGE_SLACK_M
from .deviation import (DEFAULT_FRONT_LENGTH_M, DEFAULT_MAX_DEVIATION_M, DEFAULT_TAIL_LENGTH_M,
                        PointDeviation, shield_deviation, shield_pose_from_deviation,
                        shield_reference_points, ShieldDeviation, ShieldPose)
from .errors import AlignmentError
from .landxml import (DEFAULT_ANGLE_TOLERANCE_DEG, DEFAULT_TOLERANCE_M, landxml_alignment_names,
                      NAMESPACE, read_landxml)
from .plan import PlanElement
from .profile import ProfileSegment
from .readers import CSV_COLUMNS, demo_alignment_path, load_alignment, read_alignment_csv

__all__ = [
    'Alignment', 'AlignmentError', 'AxisState', 'azimuth_deg_from_heading', 'CHAINAGE_SLACK_M',
    'CSV_COLUMNS', 'DEFAULT_ANGLE_TOLERANCE_DEG', 'DEFAULT_FRONT_LENGTH_M',
    'DEFAULT_MAX_DEVIATION_M', 'DEFAULT_TAIL_LENGTH_M', 'DEFAULT_TOLERANCE_M',
    'demo_alignment_path', 'landxml_alignment_names', 'load_alignment', 'NAMESPACE',
    'PlanElement', 'PointDeviation', 'ProfileSegment', 'read_alignment_csv', 'read_landxml',
    'shield_deviation', 'shield_pose_from_deviation', 'shield_reference_points',
    'ShieldDeviation', 'ShieldPose',
]
