"""What the executables share: a stop on SIGINT/SIGTERM, a spin loop that ends on it, errors.

rclpy's own signal handlers are not installed (``SignalHandlerOptions.NO``): they shut the
context down at once, possibly in the middle of a tick whose publish would then fail. Here a
signal only sets a flag; the spin loop returns within 0.1 s of it, and the caller destroys its
node and shuts rclpy down in order.
"""

import signal

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

__all__ = ['init_with_stop_signals', 'spin_until_stopped', 'stamp_ns',
           'stop_requested']

_stop = {'requested': False}


def stamp_ns(stamp):
    """A builtin_interfaces Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _interrupt(signum, frame):
    _stop['requested'] = True


def init_with_stop_signals(args=None):
    """rclpy.init with SIGINT and SIGTERM both setting the stop flag (a supervisor's stop)."""
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def stop_requested():
    """True once SIGINT or SIGTERM arrived."""
    return _stop['requested']


def spin_until_stopped(node, after_each=None):
    """Spin ``node`` until a stop signal (returns within 0.1 s of it) or rclpy shuts down.

    ``after_each()`` runs after every executed callback: a parameter request is then complete,
    whatever number of parameters it set one by one.
    """
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not _stop['requested'] and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if after_each is not None:
                after_each()
        node.get_logger().info('stopping')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
