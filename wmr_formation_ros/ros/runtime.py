"""
Process lifecycle shared by the nodes: init, signals, spin, clean exit.

Nodes derive from :class:`FormationNode`.  :func:`run` installs its own SIGINT
and SIGTERM handling (rclpy's is disabled) so that a node can still publish on
the way out (the follower sends zero voltages, the simulator writes its record),
and turns configuration errors raised by ``rclpy.init`` (an unparsable parameter
file) or while constructing the node (core builders
raise ``ValueError``/``KeyError`` naming the parameter) into a one-line message
and exit status 2.
"""

import signal
import sys

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

CONFIG_ERRORS = (ValueError, KeyError, ParameterException)
EXIT_CONFIG = 2


class FormationNode(Node):
    """A node that can ask :func:`run` to stop and say how the process exits."""

    def __init__(self, name, **kwargs):
        super().__init__(name, **kwargs)
        self.finished = False
        self.exit_code = 0

    def finish(self, code=0):
        """Stop spinning after the current callback; the process exits with ``code``."""
        self.finished = True
        self.exit_code = code

    def on_exit(self):
        """Last action before the node is destroyed (override; context still valid)."""


def error_message(exc):
    """Human-readable message of a configuration error (KeyError unquoted)."""
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


def run(factory, args=None, name='node'):
    """Create the node with ``factory()``, spin until a signal or ``finish``; exit code."""
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:   # e.g. a malformed --params-file
        print(f'[{name}] invalid configuration: {exc}', file=sys.stderr, flush=True)
        return EXIT_CONFIG
    stop = {'signal': None}

    def handler(signum, _frame):
        stop['signal'] = signum

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            node = factory()
        except CONFIG_ERRORS as exc:
            print(f'[{name}] invalid configuration: {error_message(exc)}', file=sys.stderr,
                  flush=True)
            return EXIT_CONFIG
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while rclpy.ok() and stop['signal'] is None and not node.finished:
                executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass
        if stop['signal'] is not None:
            node.get_logger().info(f'signal {signal.Signals(stop["signal"]).name}, exiting')
        node.on_exit()
        executor.remove_node(node)
        return node.exit_code
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, old in previous.items():
            signal.signal(sig, old)


def main_for(factory, name):
    """Console-script entry point body: run and exit with the node's status."""
    sys.exit(run(factory, args=sys.argv, name=name))
