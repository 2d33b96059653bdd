"""
Team composition of a formation run: which node processes, with which parameters.

One source of truth for ``wmr-formation run`` (:mod:`wmr_formation_ros.bringup.run`) and
``launch/formation.launch.py``: :func:`team_specs` turns a configuration (a shipped
scenario ``1``/``2``/``3``, a scenario name or a scenario parameter file, in the
``paper`` or ``default`` variant, plus extra parameter files) into an ordered list of
:class:`ProcessSpec`.  ROS is not imported here.

* simulation (``simulator=True``): ``plant_simulator`` + ``virtual_leader`` + one
  ``follower_controller`` per robot (namespace ``/<robot>``);
* hardware (``simulator=False``): leader and followers only, the robots publish
  ``/<robot>/pose`` and consume ``/<robot>/wheel_voltages``; the followers start
  disarmed (``~/arm``, issue #14) and the leader paused (``autostart:=false``,
  ``~/start``); with the simulator the followers are armed at start
  (``arm_on_start:=true``);
* lockstep (simulation only): the simulator publishes ``/clock`` and steps the
  plant once per control period after every follower answered; the leader and the
  followers run with ``lockstep:=true`` and the leader also with ``use_sim_time:=true``
  (the followers use the pose stamps, not their clock, so the leader is the
  simulator's only ``/clock`` listener and starting it last starts the run);
* ``followers_per_process`` > 1: the followers run in ``follower_team`` processes
  of that many follower nodes each (one executor per process) instead of one
  ``follower_controller`` process each;
* ``remaps`` (:func:`parse_remap`, e.g. ``follower_1:pose:=/vrpn_mocap/robot1/pose``)
  remap one topic of one follower (in a ``follower_team`` process: of that node only);
  the visualizer gets the same topics (:mod:`wmr_formation_ros.interface.remaps`);
* the safety filter (``safety.enabled`` for a follower, issue #22): unless the files
  set ``safety.neighbours``, every follower gets the team's robots (``-p``, like
  ``/**``; a follower skips its own name) and follows the other robots' pose remaps
  (:func:`neighbour_remaps`), so each hears its neighbours where their followers do;
* hardware with an arena (a lab file, docs/lab_file.md): also the ``team_guard``
  (issue #19), which starts with the team stop latched; the bringup releases it
  (``/team/release``) before it arms the followers;
* :func:`select_parts` keeps a subset of the team (``--only leader,recorder``,
  ``--only follower_2``) with exactly the parameters of the whole team, so that the
  parts started on several computers agree (docs/multi_machine.md).
"""

from dataclasses import dataclass, field
import json
import os

from .processes import node_command, PACKAGE
from ..core.config import scenario_files, WILDCARD
from ..core.simulation import Scenario
from ..interface import contract
from ..interface.remaps import observer_remaps, parse_remap, Remap, team_topics

VISUALIZER = 'formation_visualizer'
TEAM = 'follower_team'


@dataclass(frozen=True)
class ProcessSpec:
    """One node process: executable, node name, namespace, parameter files, overrides."""

    executable: str
    name: str
    namespace: str = ''
    params_files: tuple = ()
    parameters: tuple = field(default_factory=tuple)   # ((name, value), ...), applied last
    arguments: tuple = ()   # non-ROS arguments (the robots of a follower_team, their remaps)
    remaps: tuple = ()      # ((from, to), ...) of a single-node process

    @property
    def fqn(self):
        """Fully qualified node name, e.g. ``/follower_1/follower_controller``."""
        return f'{self.namespace}/{self.name}'

    @property
    def hosts_several_nodes(self):
        """Whether the process runs several nodes (no ``__node`` remap then)."""
        return self.executable == TEAM

    def ros_args(self):
        """Arguments after ``--ros-args``: remaps, parameter files, then ``-p`` overrides."""
        args = [] if self.hosts_several_nodes else ['-r', f'__node:={self.name}']
        if self.namespace:
            args += ['-r', f'__ns:={self.namespace}']
        for source, target in self.remaps:
            args += ['-r', f'{source}:={target}']
        for path in self.params_files:
            args += ['--params-file', str(path)]
        for name, value in self.parameters:
            args += ['-p', f'{name}:={format_value(value)}']
        return args

    def command(self, python=None):
        """Command line that runs this node as a module of the installed package."""
        return node_command(self.executable, self.ros_args(), self.arguments, python)


def format_value(value):
    """Render a parameter value for ``-p name:=value`` (YAML, as rcl parses it)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value) if value == '' or ':' in value or ' ' in value else value
    return str(value)


def launch_node_kwargs(spec):
    """Keyword arguments of ``launch_ros.actions.Node`` for one spec (launch wrapper)."""
    parameters = [str(p) for p in spec.params_files]
    if spec.parameters:
        parameters.append({name: (list(value) if isinstance(value, tuple) else value)
                           for name, value in spec.parameters})
    kwargs = {'package': PACKAGE, 'executable': spec.executable, 'name': spec.name,
              'parameters': parameters, 'output': 'screen'}
    if spec.hosts_several_nodes:
        del kwargs['name']   # launch_ros would remap every node of the process
    if spec.arguments:
        kwargs['arguments'] = list(spec.arguments)
    if spec.remaps:
        kwargs['remappings'] = [tuple(r) for r in spec.remaps]
    if spec.namespace:
        kwargs['namespace'] = spec.namespace
    return kwargs


def parse_bool(text):
    """Parse a launch-argument style boolean (``true``/``false``, ``1``/``0``)."""
    value = str(text).strip().lower()
    if value in ('true', '1', 'yes', 'on'):
        return True
    if value in ('false', '0', 'no', 'off'):
        return False
    raise ValueError(f'expected true or false, not {text!r}')


# parts of a team that --only names besides the robots
GUARD = 'team_guard'
PARTS = {'simulator': 'plant_simulator', 'leader': 'virtual_leader', 'visualizer': VISUALIZER,
         'guard': GUARD}
RECORDER = 'recorder'   # the bringup's own node (progress, bag, results, team arming)


def select_parts(specs, parts, robots):
    """
    Keep the processes of ``parts`` (``simulator``, ``leader``, ``visualizer``, robots).

    ``recorder`` is not a process (the bringup's own node) and is accepted; a
    ``follower_team`` process keeps only the selected robots (and their remaps).
    Raises ValueError naming an unknown part.
    """
    parts = [p.strip() for p in parts if p.strip()]
    known = set(PARTS) | {RECORDER} | set(robots)
    unknown = [p for p in parts if p not in known]
    if unknown:
        raise ValueError(f'unknown part(s) {unknown} for --only; the parts of this team are '
                         f'{sorted(PARTS) + [RECORDER]} and the robots {list(robots)}')
    wanted = set(parts)
    chosen = []
    for spec in specs:
        if spec.executable == TEAM:
            keep = tuple(a for a in spec.arguments if a.split(':', 1)[0] in wanted)
            if any(':' not in a for a in keep):
                chosen.append(ProcessSpec(spec.executable, spec.name, spec.namespace,
                                          spec.params_files, spec.parameters, keep))
        elif spec.executable == 'follower_controller':
            if spec.namespace.strip('/') in wanted:
                chosen.append(spec)
        elif any(PARTS[p] == spec.executable for p in wanted if p in PARTS):
            chosen.append(spec)
    return chosen


def load(config, variant='default', extra=()):
    """Return the parameter files and the :class:`Scenario` of a configuration."""
    files = [str(f) for f in scenario_files(config, variant, extra)]
    return files, Scenario(files)


def _nest(flat):
    """Dotted parameter names back into nested mappings (a ROS 2 parameter file body)."""
    tree = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def replicated_file(config, n_robots, path, variant='default', extra=()):
    """
    Write a parameter file that grows the team of ``config`` to ``n_robots`` followers.

    Loaded after the configuration's files it sets ``robots``, every initial pose and
    every formation vector as :meth:`Scenario.replicated` does (follower ``j`` copies
    follower ``j mod N``, shifted by 2 m per copy).  Returns ``path``.
    """
    import yaml
    from ..core.simulation import follower_node, SIMULATOR_NODE
    _files, scenario = load(config, variant, extra)
    team = scenario.replicated(int(n_robots))
    sim = {k: v for k, v in team.merged.get(SIMULATOR_NODE, {}).items()
           if k.startswith('initial_poses.')}
    document = {'/**': {'ros__parameters': {'robots': list(team.robots)}},
                SIMULATOR_NODE: {'ros__parameters': _nest(sim)}}
    for robot in team.robots:
        section = {k: v for k, v in team.merged.get(follower_node(robot), {}).items()
                   if k.startswith('formation.')}
        document[follower_node(robot)] = {'ros__parameters': _nest(section)}
    with open(path, 'w') as stream:
        yaml.safe_dump(document, stream, sort_keys=False)
    return path


# rmw_fastrtps_cpp with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (every simulated run) sends
# its discovery announcements to the first 32 participant ports of the domain only
# (maxInitialPeersRange = 32): a 33rd participant on this computer is found by those 32
# but not by later ones, so e.g. a leader started last never reaches followers 32, 33
# (measured, issue #21: those followers never get a reference and never answer)
MAX_LOCAL_PARTICIPANTS = 32


class ParticipantLimit(ValueError):
    """A team layout with more DDS participants on this computer than discovery reaches."""


def default_followers_per_process(n_followers, simulator=True, cores=None):
    """
    Followers per process when not asked (issue #21).

    Hardware: 1 (a follower runs on its robot's computer).  A simulated team: its
    followers spread evenly over one ``follower_team`` process per core (``cores``,
    default ``os.cpu_count()``), one ``follower_controller`` each when that is 1 per
    process.  Measured in lockstep on this 2-core machine (BENCHMARKS.md, issue #21):
    4 followers 4.4 ms per step in 2 x 2 against 7.0 in 4 x 1 and 6.5 in 1 x 4; 8
    followers 8.5 ms in 2 x 4 against 14.6 in 8 x 1; 32 followers 28.0 ms in 2 x 16,
    29.3 in 4 x 8 (35 processes cannot connect: :data:`MAX_LOCAL_PARTICIPANTS`).
    """
    n = int(n_followers)
    if not simulator or n <= 1:
        return 1
    groups = max(1, min(n, int(cores or os.cpu_count() or 1)))
    return -(-n // groups)


TEAM_TRANSPORT_FROM = 16   # simulated followers from which `run` uses the team transport


def default_team_transport(n_followers, simulator=True, bag=False, remaps=()):
    """
    Whether ``run`` uses the team transport when not asked (issue #21).

    A simulated team of at least :data:`TEAM_TRANSPORT_FROM` followers, without a bag
    (it records the per-robot topics) or remaps (they move per-robot topics): there the
    per-robot contract costs the real-time goals (BENCHMARKS.md section 10: 32 followers
    miss 3.5 % of periods per robot, 0.2 % with the team transport).  Smaller teams keep
    one topic per robot, which ``ros2 topic echo`` shows robot by robot.
    """
    return bool(simulator and not bag and not remaps and int(n_followers) >= TEAM_TRANSPORT_FROM)


def check_participants(specs, others=1, limit=MAX_LOCAL_PARTICIPANTS):
    """
    Raise :class:`ParticipantLimit` if ``specs`` + ``others`` exceed ``limit`` participants.

    Every node process is one DDS participant; ``others`` counts the rest on this
    computer (the bringup's own node).  Only for localhost discovery.
    """
    count = len(specs) + int(others)
    if count > limit:
        followers = sum(len([a for a in s.arguments if ':' not in a]) if s.executable == TEAM
                        else 1 for s in specs
                        if s.executable in (TEAM, 'follower_controller'))
        raise ParticipantLimit(
            f'{count} DDS participants (processes) on this computer, but with '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST Fast DDS discovers at most {limit} '
            '(maxInitialPeersRange): participants beyond never find each other (followers '
            f'without a reference); host the {followers} followers in fewer processes '
            '(--followers-per-process)')


FIGURE_EIGHT = {'type': 'figure_eight', 'center': [0.0, 0.0], 'amplitude': 15.0,
                'omega': 0.03}   # as config/team_8_figure_eight.yaml: peak speed 0.64 m/s


def figure_eight_team(n_robots, per_row=4, spacing=1.5, behind=1.0):
    """
    Return the parameter-file document of ``n_robots`` followers on a figure-eight leader.

    The slots form a grid behind the leader (issue #21): rows of ``per_row`` followers,
    ``spacing`` m apart across and between rows, the first row ``spacing`` m behind the
    leader; follower ``j`` sits in row ``j // per_row``.  Formation vector of a slot
    ``b`` m behind and ``y`` m to the left of the leader, in the follower's own frame
    (eq. (9)): ``rho = hypot(b, y)``, ``theta = atan2(-y, b)``.  Initial poses:
    ``behind`` m behind (along -x) the slot at t = 0, heading pi/4 (the leader's).

    Parameters
    ----------
    n_robots : int
        Followers.
    per_row : int
        Followers per row.
    spacing : float
        m between neighbouring slots (across and between rows).
    behind : float
        m from each initial pose to its slot.

    Returns
    -------
    dict
        The document (``/**``, ``/virtual_leader``, ``/plant_simulator``, one section
        per follower), to be loaded after the variant's files.

    """
    import math
    n_robots, per_row = int(n_robots), int(per_row)
    if n_robots < 1 or per_row < 1:
        raise ValueError(f'need at least one follower and one per row, got {n_robots}, '
                         f'{per_row}')
    heading = math.pi / 4.0   # the leader's at t = 0 (x = A sin wt, y = A/2 sin 2wt)
    names = [f'follower_{j + 1}' for j in range(n_robots)]
    poses, sections = {}, {}
    for j, name in enumerate(names):
        row, column = divmod(j, per_row)
        width = min(per_row, n_robots - row * per_row)
        b = spacing * (row + 1)
        y = spacing * (column - (width - 1) / 2.0)
        rho, theta = math.hypot(b, y), math.atan2(-y, b)
        slot = (-b * math.cos(heading) - y * math.sin(heading),
                -b * math.sin(heading) + y * math.cos(heading))
        poses[name] = [round(slot[0] - behind, 6), round(slot[1], 6), heading]
        sections[f'/{name}/follower_controller'] = {'ros__parameters': {'formation': {
            'rho': round(rho, 12), 'theta': round(theta, 12)}}}
    document = {
        '/**': {'ros__parameters': {'scenario_name': f'team_{n_robots}_figure_eight',
                                    'scenario_duration': 120.0, 'robots': names}},
        '/virtual_leader': {'ros__parameters': {'leader': dict(FIGURE_EIGHT)}},
        '/plant_simulator': {'ros__parameters': {'initial_poses': poses}}}
    document.update(sections)
    return document


def write_figure_eight_team(n_robots, path, per_row=4, spacing=1.5, behind=1.0):
    """Write :func:`figure_eight_team` to ``path`` (a ROS 2 parameter file); return it."""
    import yaml
    document = figure_eight_team(n_robots, per_row, spacing, behind)
    with open(path, 'w') as stream:
        stream.write(f'# {n_robots} followers behind a figure-eight virtual leader '
                     '(lemniscate of Gerono), issue #21.\n'
                     '# Written by wmr_formation_ros.bringup.team.write_figure_eight_team: '
                     f'slots on a grid behind\n# the leader (rows of {per_row}, {spacing} m '
                     f'apart), initial poses {behind} m behind (along -x) their slots.\n'
                     '# Loaded after config/paper.yaml and config/corrections.yaml like the '
                     "paper's scenarios.\n")
        yaml.safe_dump(document, stream, sort_keys=False, default_flow_style=None)
    return path


def safety_neighbours(scenario):
    """
    Return the ``safety.neighbours`` a team's followers get from the bringup, or None.

    The team's robots (each follower skips its own name) when a follower of ``scenario``
    has ``safety.enabled`` and none of the files lists ``safety.neighbours``; None
    otherwise (filter off, or the files say whom each follower hears).
    """
    views = [scenario.follower_params(robot) for robot in scenario.robots]
    if not any(view.get('safety.enabled') is True for view in views):
        return None
    if any('safety.neighbours' in view for view in views):
        return None
    return tuple(scenario.robots)


def neighbour_remaps(topics, robot):
    """
    Return the rcl remaps ``((from, to), ...)`` of ``robot``'s follower for its neighbours.

    Each other robot's contract pose ``/<other>/pose`` goes where that robot's own
    follower reads it (``topics``: :func:`~..interface.remaps.team_topics`).
    """
    others = {r: t for r, t in topics.items() if r != robot}
    return observer_remaps(others, (contract.POSE.name,))


def team_specs(config, variant='default', simulator=True, lockstep=False, duration=None,
               record_path=None, extra=(), visualizer=False, wait_for_start=False,
               followers_per_process=1, remaps=(), state_record_dir=None, guard=None,
               team_transport=False):
    """
    Return the ordered :class:`ProcessSpec` list of a team.

    Parameters
    ----------
    config : str or int
        ``1``, ``2``, ``3``, a scenario name or a scenario parameter file.
    variant : str
        ``paper`` or ``default``.
    simulator : bool
        Start the plant simulator (else hardware: leader and followers only).
    lockstep : bool
        The simulator steps the team through ``/clock`` (needs ``simulator``).
    duration : float, optional
        s after which a simulated run ends; default the scenario's ``T_f``.
    record_path : path, optional
        The simulator's ``.npz`` record.
    extra : sequence of path
        Parameter files applied after the scenario's.
    visualizer : bool
        Also start ``formation_visualizer``.
    wait_for_start : bool
        A lockstep simulator waits for a ``~/start`` call (the bringup calls it once
        its recorder matched every publisher).
    followers_per_process : int
        Followers per ``follower_team`` process (1: one ``follower_controller`` each).
    remaps : sequence of str or Remap
        Per-robot topic remaps ``ROBOT:FROM:=TO`` (:func:`parse_remap`).
    state_record_dir : path, optional
        The followers write their controller-state rows there at exit
        (``state_record_dir`` parameter: ``<robot>.npy``).
    guard : bool, optional
        Start the ``team_guard`` (issue #19: geometry, follower silence, the team stop
        latch); default: on hardware when the configuration has an arena (a lab file),
        never with the simulator unless asked.
    team_transport : bool
        The followers run in ``follower_team`` processes (also with
        ``followers_per_process`` 1) with the team transport (``/team/poses`` in,
        ``/team/wheel_voltages`` out; issue #21).  Needs the simulator; no remaps.

    Returns
    -------
    list of ProcessSpec
        Simulator first, then the leader, the followers, the guard, the visualizer.

    Raises
    ------
    ValueError
        Lockstep without the simulator (only it can drive ``/clock``),
        ``followers_per_process`` < 1, or the team transport without the simulator or
        with remaps.

    """
    if lockstep and not simulator:
        raise ValueError('lockstep needs the plant simulator (it publishes /clock)')
    files, scenario = load(config, variant, extra)
    files = tuple(files)
    # only the leader runs on sim time (it needs /clock); the followers work on the pose
    # stamps, so in lockstep the leader is the simulator's only /clock listener
    stepped = (('lockstep', True),) if lockstep else ()
    # simulated robots: armed at start (the paper's transient); real ones wait for ~/arm
    follower_params = ((('arm_on_start', True),) if simulator else ()) + stepped
    if state_record_dir is not None:
        follower_params += (('state_record_dir', str(state_record_dir)),)
    specs = []
    if simulator:
        params = [('mode', 'lockstep' if lockstep else 'realtime'),
                  ('duration', float(scenario.duration if duration is None else duration))]
        if lockstep and wait_for_start:
            params.append(('autostart', False))
        if record_path:
            params.append(('record_path', str(record_path)))
        specs.append(ProcessSpec('plant_simulator', 'plant_simulator', '', files,
                                 tuple(params)))
    leader_params = (('use_sim_time', True),) + stepped if lockstep else ()
    if not simulator:
        leader_params = (('autostart', False),)   # paused: docs/hardware.md
    specs.append(ProcessSpec('virtual_leader', 'virtual_leader', '', files, leader_params))
    per = int(followers_per_process)
    if per < 1:
        raise ValueError(f'followers_per_process must be >= 1, not {per}')
    remaps = [r if isinstance(r, Remap) else parse_remap(r) for r in remaps]
    if team_transport and not simulator:
        raise ValueError('the team transport needs the plant simulator (it writes /team/poses)')
    if team_transport and remaps:
        raise ValueError('per-robot remaps do not apply with the team transport')
    topics = team_topics(scenario.robots, remaps, simulator)   # ValueError: bad remaps
    neighbours = safety_neighbours(scenario)
    if neighbours is not None:   # the filter hears the team (issue #22)
        follower_params += (('safety.neighbours', neighbours),)
    filtered = any(scenario.follower_params(r).get('safety.enabled') is True
                   for r in scenario.robots)

    def heard(robot):   # the neighbours' pose remaps of robot's follower
        return neighbour_remaps(topics, robot) if filtered else ()
    if team_transport:
        follower_params += (('team_transport', True),)
    if per == 1 and not team_transport:
        for robot in scenario.robots:
            specs.append(ProcessSpec('follower_controller', 'follower_controller',
                                     f'/{robot}', files, follower_params,
                                     remaps=tuple((r.source, r.target) for r in remaps
                                                  if r.robot == robot) + heard(robot)))
    else:
        robots = scenario.robots
        for j in range(0, len(robots), per):
            group = robots[j:j + per]
            specs.append(ProcessSpec(TEAM, f'{TEAM}_{j // per + 1}', '', files,
                                     follower_params, tuple(group) + tuple(
                                         r.argument() for r in remaps if r.robot in group)
                                     + tuple(Remap(robot, src, dst).argument()
                                             for robot in group for src, dst in heard(robot))))
    if guard is None:
        guard = not simulator and 'arena.x' in scenario.merged.get(WILDCARD, {})
    if guard:   # it watches the poses and commands where the followers' remaps put them
        specs.append(ProcessSpec(GUARD, GUARD, '', files, (), remaps=observer_remaps(
            topics, (contract.POSE.name, contract.WHEEL_VOLTAGES.name))))
    if visualizer:
        rho, theta = scenario.formation()
        source = contract.pose_source(simulator)
        # the poses the followers read, wherever a remap put them
        moved = observer_remaps(topics, (source.name,))
        specs.append(ProcessSpec(VISUALIZER, VISUALIZER, '', files, (
            ('formation_rho', tuple(float(r) for r in rho)),
            ('formation_theta', tuple(float(t) for t in theta)),
            ('source', source.name)), remaps=moved))
    return specs
