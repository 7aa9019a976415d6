"""shield_ik_ros: the ROS 2 Jazzy node serving shield_ik_core's setpoints at a fixed rate.

Executables: ``shield_ik_node`` (:mod:`.node`), ``fake_guidance`` (:mod:`.fake_guidance`) and
``record_setpoints`` (:mod:`.record`). Topics, parameters and QoS: docs/node.md.
"""

__version__ = '0.1.0'
