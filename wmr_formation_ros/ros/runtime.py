"""
Process lifecycle shared by the nodes: init, signals, spin, clean exit.

Nodes derive from :class:`FormationNode`.  :func:`run` installs its own SIGINT
and SIGTERM handling (rclpy's is disabled) so that a node can still publish on
the way out (the follower sends zero voltages, the simulator writes its record) -- also when
an exception escapes a callback (logged, exit actions, exit status 1),
and turns configuration errors raised by ``rclpy.init`` (an unparsable parameter
file) or while constructing the node (core builders
raise ``ValueError``/``KeyError`` naming the parameter) into a one-line message
and exit status 2.  Each node then logs one warning listing the parameters of its
files that no node of the package declares (:func:`.known.warn_undeclared`).

The executor is rclpy's C++ ``rclpy.experimental.EventsExecutor`` (callbacks are
dispatched without rebuilding a Python wait set per message, about an order of
magnitude less CPU per message); ``WMR_FORMATION_EXECUTOR=single`` (environment)
selects the ``SingleThreadedExecutor`` instead, which is also the fall-back when
the events executor is not available in the installed rclpy.
"""

import os
import signal
import sys
import traceback

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .known import warn_undeclared
from ..interface.executors import EXECUTOR_ENV, EXECUTORS
from ..supervision.log_lines import LogLevel

CONFIG_ERRORS = (ValueError, KeyError, ParameterException)
EXIT_CONFIG = 2
EXIT_FAULT = 1   # an exception escaped every callback guard


def executor_kind():
    """Executor the nodes use: ``$WMR_FORMATION_EXECUTOR`` (``events`` | ``single``)."""
    kind = os.environ.get(EXECUTOR_ENV, '').strip().lower() or 'events'
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV} must be one of {EXECUTORS}, not {kind!r}')
    return kind


def make_executor(context=None, kind=None):
    """Create the configured executor (``events`` falls back to single-threaded)."""
    if (kind or executor_kind()) == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:   # an rclpy without the experimental executor
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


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


def write_logs(logger, lines):
    """
    Write the ``(level, text)`` lines a ROS-free decision object collected to ``logger``.

    ``level`` is a :class:`~..supervision.log_lines.LogLevel` (a ``StrEnum``: its plain
    strings ``'error'``/``'warning'``/``'info'`` are equal to it); ``ERROR`` and ``WARNING``
    as such, anything else as info; one call site per severity (rclpy caches the severity
    of a call site).
    """
    for level, text in lines:
        if level == LogLevel.ERROR:
            logger.error(text)
        elif level == LogLevel.WARNING:
            logger.warning(text)
        else:
            logger.info(text)


def error_message(exc):
    """Human-readable message of a configuration error (KeyError unquoted)."""
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


def run(factory, args=None, name='node'):
    """
    Create the node(s) with ``factory()``, spin until a signal or ``finish``; exit code.

    ``factory`` returns one node or a list of nodes (several nodes in one process,
    one executor); the process stops when any of them finishes and exits with the
    largest exit code.
    """
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:   # e.g. a malformed --params-file
        print(f'[{name}] invalid configuration: {exc}', file=sys.stderr, flush=True)
        return EXIT_CONFIG
    stop = {'signal': None}

    def handler(signum, _frame):
        stop['signal'] = signum

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    nodes = []
    try:
        try:
            kind = executor_kind()
            made = factory()
            nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        except CONFIG_ERRORS as exc:
            print(f'[{name}] invalid configuration: {error_message(exc)}', file=sys.stderr,
                  flush=True)
            return EXIT_CONFIG
        for node in nodes:
            warn_undeclared(node)   # a misspelt key in a file would silently do nothing
        executor = make_executor(kind=kind)
        for node in nodes:
            executor.add_node(node)
        try:
            while rclpy.ok() and stop['signal'] is None \
                    and not any(node.finished for node in nodes):
                executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass
        except Exception as exc:   # noqa: B902 - an error no callback caught: stop safely
            for node in nodes:
                node.get_logger().error(f'unhandled {type(exc).__name__}: {exc}; exiting '
                                        'after the exit actions (zero voltages)')
                node.exit_code = max(node.exit_code, EXIT_FAULT)
            traceback.print_exc()
        for node in nodes:
            if stop['signal'] is not None:
                node.get_logger().info(f'signal {signal.Signals(stop["signal"]).name}, exiting')
            node.on_exit()
        for node in nodes:
            executor.remove_node(node)
        return max(node.exit_code for node in nodes) if nodes else 0
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, old in previous.items():
            signal.signal(sig, old)


def main_for(factory, name):
    """Console-script entry point body: run and exit with the node's status."""
    sys.exit(run(factory, args=sys.argv, name=name))
