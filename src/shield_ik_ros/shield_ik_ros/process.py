"""What the executables share: a stop on SIGINT/SIGTERM, a spin loop that ends on it, errors.

rclpy's own signal handlers are not installed (``SignalHandlerOptions.NO``): they shut the
context down at once, possibly in the middle of a tick whose publish would then fail. Here a
signal only sets a flag; the spin loop returns within 0.1 s of it, and the caller destroys its
node and shuts rclpy down in order.
"""

import signal
import sys

import rclpy
import rclpy.logging
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from shield_ik_core.machine import ConfigError
from shield_ik_core.schema import ParameterError

__all__ = ['EXIT_CONFIG_ERROR', 'init_with_stop_signals', 'run_node', 'spin_until_stopped',
           'stamp_ns', 'stop_requested']

#: Exit status for an invalid start-up parameter (every executable).
EXIT_CONFIG_ERROR = 2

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


def run_node(factory, name, args=None, errors=()):
    """The executables' ``main``: start ``factory()``, spin until stopped, shut down in order.

    A :class:`~shield_ik_core.schema.ParameterError` or
    :class:`~shield_ik_core.machine.ConfigError` (or one of ``errors``) raised by the
    constructor is logged as the invalid configuration it names, and the process exits with
    status 2 (as shield_ik_node).
    """
    init_with_stop_signals(args)
    try:
        node = factory()
    except (ParameterError, ConfigError, *errors) as exc:
        rclpy.logging.get_logger(name).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(EXIT_CONFIG_ERROR)
    try:
        spin_until_stopped(node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
