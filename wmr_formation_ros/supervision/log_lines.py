"""
Log lines of the ROS-free decision objects: a level type instead of level strings; no ROS.

A decision object (the follower's supervisor, its neighbours, the parameter-change rules)
collects :class:`LogLine` values; the node writes them with
:func:`wmr_formation_ros.ros.runtime.write_logs`.  :class:`LogLevel` is a ``StrEnum``,
so a line still compares equal to ``('warning', text)`` and unpacks as ``level, text``.
"""

from enum import StrEnum
from typing import NamedTuple


class LogLevel(StrEnum):
    """Severity of a :class:`LogLine` (the ROS logger method of the same name)."""

    INFO = 'info'
    WARNING = 'warning'
    ERROR = 'error'


class LogLine(NamedTuple):
    """One line for the node's logger."""

    level: LogLevel
    text: str


def info(text):
    """Return an :attr:`LogLevel.INFO` line."""
    return LogLine(LogLevel.INFO, text)


def warning(text):
    """Return a :attr:`LogLevel.WARNING` line."""
    return LogLine(LogLevel.WARNING, text)


def error(text):
    """Return a :attr:`LogLevel.ERROR` line."""
    return LogLine(LogLevel.ERROR, text)
