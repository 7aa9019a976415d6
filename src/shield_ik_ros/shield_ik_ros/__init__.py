"""shield_ik_ros: the ROS 2 Jazzy node serving shield_ik_core's setpoints at a fixed rate.

Executables: ``shield_ik_node`` (:mod:`.node`), and the test and demo tools ``fake_guidance``
(:mod:`.fake_guidance`), ``fake_hydraulics`` (:mod:`.fake_hydraulics`) and ``record_setpoints``
(:mod:`.record`). The node's topics, parameters and QoS: docs/node.md; the tools: docs/tools.md.
"""

__version__ = '0.1.0'
