"""
Launch a formation team (thin wrapper over :mod:`wmr_formation_ros.bringup.team`).

``ros2 launch wmr_formation_ros formation.launch.py config:=1 variant:=default
simulator:=true lockstep:=false visualizer:=true`` starts exactly the processes that
``wmr-formation run`` starts (same specs, through ``team.launch_node_kwargs``);
``duration`` (s, simulator only) defaults to the scenario's ``T_f``; ``only`` keeps a
comma-separated subset of the team (``leader``, ``simulator``, ``guard``, ``visualizer``,
robot names) and ``remap`` takes ``;``-separated per-robot remaps
``follower_1:pose:=/vrpn_mocap/robot1/pose`` (docs/multi_machine.md).  With
``simulator:=false`` and a lab file (``config:=my_lab.yaml``, it has an arena) the
``team_guard`` starts too, with the team stop latched: ``wmr-formation arm`` releases it
and arms the followers, ``wmr-formation start`` starts the leader (docs/hardware.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from wmr_formation_ros.bringup.team import (launch_node_kwargs, load, parse_bool, select_parts,
                                            team_specs)

ARGUMENTS = (
    ('config', '1', 'scenario 1, 2, 3, a scenario name or a scenario parameter file'),
    ('variant', 'default', "'paper' (printed values), 'corrected' (+ corrections.yaml) or "
     "'default' (+ tuned.yaml)"),
    ('simulator', 'true', 'true: plant_simulator; false: hardware (leader + followers)'),
    ('lockstep', 'false', 'true: the simulator steps the team through /clock'),
    ('visualizer', 'false', 'true: also formation_visualizer (/formation/markers)'),
    ('duration', '', 's of simulated time; empty = the scenario length'),
    ('only', '', 'comma-separated parts to start (leader, simulator, guard, visualizer, '
     'robots); empty = all'),
    ('remap', '', "';'-separated per-robot remaps ROBOT:FROM:=TO"),
    ('team_transport', 'false', 'true (simulation): the followers in follower_team processes '
     'on /team/poses and /team/wheel_voltages (docs/running_nodes.md)'),
)


def node_kwargs(config, variant, simulator, lockstep, visualizer, duration='', only='',
                remap='', team_transport='false'):
    """Node keyword arguments of a team from launch-argument strings (no launch import)."""
    specs = team_specs(config, variant, parse_bool(simulator), parse_bool(lockstep),
                       float(duration) if duration else None,
                       visualizer=parse_bool(visualizer),
                       remaps=[r for r in remap.split(';') if r.strip()],
                       team_transport=parse_bool(team_transport))
    if only.strip():
        specs = select_parts(specs, only.split(','), load(config, variant)[1].robots)
    return [launch_node_kwargs(spec) for spec in specs]


def _nodes(context):
    values = {name: LaunchConfiguration(name).perform(context) for name, *_ in ARGUMENTS}
    return [Node(**kwargs) for kwargs in node_kwargs(**values)]


def generate_launch_description():
    """Launch description: the arguments, then the team's nodes."""
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
