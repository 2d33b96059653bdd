"""
Several follower controllers in one process: one node per robot, one executor.

``follower_team ROBOT [ROBOT ...] --ros-args --params-file ...`` runs a
:class:`~wmr_formation_ros.nodes.follower_controller.FollowerController` in the
namespace ``/<ROBOT>`` for every robot named on the command line; without robot
arguments, one for every entry of the ``robots`` parameter (the ``/**`` section of
the scenario files), read by a short-lived ``follower_team`` node.  Every follower
node reads its parameters from the same files as a separate process would (its
``/<robot>/follower_controller`` section, ``-p`` overrides act on all of them) and
behaves exactly like ``follower_controller``: same topics, QoS, fail-safe and
lockstep rules.  Do not remap ``__node`` or ``__ns`` (that would rename every node),
and do not remap ``pose`` with ``-r`` (that remaps it for every node): an argument
``ROBOT:FROM=TO`` (``follower_1:pose=/vrpn_mocap/robot1/pose``; ``:=`` would be rcl's
deprecated global remap) remaps a topic of that robot's node only.

Hosting many followers in one process saves the per-process interpreter, DDS
participant and memory (BENCHMARKS.md); the followers then share one core.
"""

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .follower_controller import FollowerController
from ..interface.remaps import parse_remap
from ..ros.runtime import main_for

NAME = 'follower_team'


def robots_from(argv):
    """Robot names given before ``--ros-args`` (empty: use the ``robots`` parameter)."""
    return [a.strip('/') for a in remove_ros_args(args=list(argv))[1:]
            if a.strip('/') and '=' not in a]


def remaps_from(argv):
    """Per-robot remaps ``ROBOT:FROM=TO`` given before ``--ros-args``: {robot: [(from, to)]}."""
    remaps = {}
    for arg in remove_ros_args(args=list(argv))[1:]:
        if '=' in arg:
            remap = parse_remap(arg, '=')
            remaps.setdefault(remap.robot, []).append((remap.source, remap.target))
    return remaps


def robots_parameter():
    """Read the ``robots`` parameter with a temporary node."""
    node = Node(NAME)
    try:
        node.declare_parameter('robots', Parameter.Type.STRING_ARRAY)
        value = node.get_parameter('robots').value
    finally:
        node.destroy_node()
    if not value:
        raise ValueError("no robots: name them as arguments or set parameter 'robots'")
    return list(value)


def build_team(robots=None, remaps=None):
    """Create one follower node per robot (``None``: the ``robots`` parameter)."""
    robots = list(robots) if robots else robots_parameter()
    remaps = dict(remaps or {})
    if len(set(robots)) != len(robots):
        raise ValueError(f'robot names must be unique, got {robots}')
    strangers = sorted(set(remaps) - set(robots))
    if strangers:
        raise ValueError(f'remap for {strangers}: not hosted here ({robots})')
    nodes = []
    try:
        for robot in robots:
            nodes.append(FollowerController(namespace=f'/{robot}',
                                            remaps=remaps.get(robot, ())))
    except Exception:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def main(args=None):
    """Entry point of ``follower_team``."""
    robots, remaps = robots_from(sys.argv), remaps_from(sys.argv)
    main_for(lambda: build_team(robots, remaps), NAME)


if __name__ == '__main__':
    main()
