"""QoS profiles of the node's topics, shared by the node and the tools that talk to it."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['INPUT_QOS', 'SETPOINT_QOS', 'RING_QOS', 'GUIDANCE_QOS']

#: Inputs: best effort accepts publishers of either reliability; guidance is a stream where the
#: newest sample matters, so a lost one is replaced by the next.
INPUT_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=10, durability=DurabilityPolicy.VOLATILE)
#: Outputs: reliable (a reliable subscriber matches; best-effort ones match too), keep last 10,
#: volatile (a late joiner must not act on an old setpoint).
SETPOINT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, depth=10,
                          durability=DurabilityPolicy.VOLATILE)
#: ring_transforms: every change of reference, kept for late joiners (a steering node or a
#: recorder started mid-drive must know every ring), reliable.
RING_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: shield_steering's guidance fixes: best effort, only the newest (each fix replans; one that
#: waited behind a slow replan is stale).
GUIDANCE_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                          history=HistoryPolicy.KEEP_LAST, depth=1,
                          durability=DurabilityPolicy.VOLATILE)
