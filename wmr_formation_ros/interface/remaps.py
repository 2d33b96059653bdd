"""
Per-robot topic remaps of the followers and the real topic names they give (no ROS import).

``wmr-formation run --remap ROBOT:FROM:=TO`` (:func:`parse_remap`) remaps one topic
of one follower (node ``follower_controller`` in namespace ``/<robot>``).  Everything
else that touches that robot's topics -- the bringup's recorder and its wait for the
followers' publishers, the visualizer, the bag's team metadata and the bag readers --
resolves the contract name through the same remaps here (:func:`resolve`), as rcl
does for the node:

* a name is expanded against the node: an absolute name stays, ``~`` and ``~/x`` are
  the node's private names (``/<robot>/follower_controller/x``), a relative one goes
  into the namespace (``pose`` -> ``/<robot>/pose``); ``{node}`` and ``{ns}`` are
  substituted (:func:`expand`);
* a rule matches when its expanded ``FROM`` equals the expanded topic name; the first
  matching rule of the robot wins; its ``TO`` is expanded the same way
  (``wheel_voltages:=base/commands`` -> ``/<robot>/base/commands``).

Only a follower's own topics follow its remaps: ``ground_truth`` is published by the
simulator (not remapped), and a remap of a global topic (``/leader/reference``,
``/diagnostics``) changes what that one follower uses, while the recorder keeps the
global name (the leader and the other nodes publish there).  :func:`team_topics`
refuses remaps that give two robots (or two topics of one robot) the same topic: two
followers reading one pose stream, or writing one motor driver, is a wiring mistake.
"""

from dataclasses import dataclass
import re

from . import contract

NODE = 'follower_controller'   # node name of every follower (its namespace: /<robot>)
# the per-robot contract topics a follower itself subscribes or publishes
FOLLOWER_TOPICS = (contract.POSE, contract.WHEEL_VOLTAGES, contract.WHEEL_VOLTAGES_STAMPED,
                   contract.CONTROLLER_STATE)
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


@dataclass(frozen=True)
class Remap:
    """One topic remap of one follower: ``robot:source:=target``."""

    robot: str
    source: str
    target: str

    def argument(self):
        """
        Return the ``follower_team`` argument ``robot:source=target``.

        (``:=`` outside ``--ros-args`` is rcl's deprecated global remap syntax.)
        """
        return f'{self.robot}:{self.source}={self.target}'

    def text(self):
        """Return the ``--remap`` form ``robot:source:=target``."""
        return f'{self.robot}:{self.source}:={self.target}'


def parse_remap(text, sep=':='):
    """
    Parse ``ROBOT:FROM:=TO`` (``follower_1:pose:=/vrpn_mocap/robot1/pose``).

    Raises
    ------
    ValueError
        Not of that form, ``FROM`` is ``__node`` / ``__ns``, or ``FROM`` / ``TO`` is
        not a valid topic name (:func:`expand`).

    """
    head, sep, target = str(text).partition(sep)
    robot, colon, source = head.partition(':')
    if not (sep and colon and robot.strip('/') and source and target):
        raise ValueError(f'a remap is ROBOT:FROM:=TO (e.g. follower_1:pose:=/vrpn_mocap/'
                         f'robot1/pose), not {text!r}')
    remap = Remap(robot.strip('/'), source, target)
    if source.startswith('__'):
        raise ValueError(f'remap {text!r}: a remap moves a topic; {source} (the name or '
                         'the namespace of the node) is set by the team (robot = namespace)')
    try:
        expand(source, f'/{remap.robot}')
        expand(target, f'/{remap.robot}')
    except ValueError as exc:
        raise ValueError(f'remap {text!r}: {exc}') from None
    return remap


def expand(name, namespace, node=NODE):
    """
    Return the fully qualified topic name of ``name`` for a node, as rcl expands it.

    Parameters
    ----------
    name : str
        Absolute (``/a/b``), private (``~``, ``~/a``) or relative (``a/b``) name;
        ``{node}`` and ``{ns}`` (``{namespace}``) are substituted.
    namespace : str
        The node's namespace, e.g. ``/follower_1``.
    node : str
        The node's name.

    Raises
    ------
    ValueError
        An empty name or token, or a token that is not ``[A-Za-z_][A-Za-z0-9_]*``.

    """
    ns = '/' + str(namespace).strip('/')
    text = str(name).replace('{node}', node).replace('{namespace}', ns).replace('{ns}', ns)
    if text == '~':
        full = f'{ns.rstrip("/")}/{node}'
    elif text.startswith('~/'):
        full = f'{ns.rstrip("/")}/{node}/{text[2:]}'
    elif text.startswith('/'):
        full = text
    else:
        full = f'{ns.rstrip("/")}/{text}'
    tokens = full[1:].split('/')
    bad = [t for t in tokens if not _TOKEN.match(t)]
    if not text or bad:
        raise ValueError(f'{name!r} is not a valid topic name (tokens are letters, digits '
                         f'and underscores, not starting with a digit: {bad})')
    return full


def resolve(name, robot, remaps=()):
    """
    Return the topic that robot ``robot``'s follower really uses for ``name``.

    Parameters
    ----------
    name : str
        The follower's own name of the topic (``pose``, ``wheel_voltages``, or a
        full name such as ``/follower_1/pose``).
    robot : str
        The robot (the follower's namespace).
    remaps : sequence of Remap or str
        The team's remaps (:func:`parse_remap`); other robots' are ignored.

    Returns
    -------
    str
        The fully qualified topic name after the first matching remap (the contract
        name expanded in ``/<robot>`` if none matches).

    """
    ns = f'/{robot}'
    full = expand(name, ns)
    for remap in remaps:
        remap = remap if isinstance(remap, Remap) else parse_remap(remap)
        if remap.robot == robot and expand(remap.source, ns) == full:
            return expand(remap.target, ns)
    return full


def robot_topics(robot, remaps=(), simulator=True):
    """
    Return ``{contract name: real topic}`` of the per-robot topics a recorder records.

    ``pose``, ``wheel_voltages`` and ``controller_state`` follow the follower's remaps;
    ``ground_truth`` (with the simulator only) is the simulator's and keeps its name.
    """
    out = {}
    for topic in contract.ROBOT_TOPICS:
        if topic is contract.GROUND_TRUTH:
            if simulator:
                out[topic.name] = topic.of(robot)
        else:
            out[topic.name] = resolve(topic.name, robot, remaps)
    return out


def team_topics(robots, remaps=(), simulator=True):
    """
    Return ``{robot: {contract name: real topic}}`` for a team (:func:`robot_topics`).

    Raises
    ------
    ValueError
        A remap names a robot not in ``robots``, or two robots (or two topics of one
        robot) end up on the same topic, among the follower's own topics
        (:data:`FOLLOWER_TOPICS`) and the recorded ones.

    """
    robots = list(robots)
    remaps = [r if isinstance(r, Remap) else parse_remap(r) for r in remaps]
    strangers = sorted({r.robot for r in remaps} - set(robots))
    if strangers:
        raise ValueError(f'remap for {strangers}: not a robot of the team {robots}')
    users = {}
    for robot in robots:
        names = {t.name: resolve(t.name, robot, remaps) for t in FOLLOWER_TOPICS}
        if simulator:
            names[contract.GROUND_TRUTH.name] = contract.GROUND_TRUTH.of(robot)
        for name, real in names.items():
            users.setdefault(real, []).append(f'{robot}:{name}')
    shared = {real: who for real, who in users.items() if len(who) > 1}
    if shared:
        real, who = sorted(shared.items())[0]
        raise ValueError(f'the remaps put {" and ".join(who)} on the same topic {real} '
                         '(each robot needs its own pose stream and its own command topic)')
    return {robot: robot_topics(robot, remaps, simulator) for robot in robots}


def observer_remaps(topics, names):
    """
    Return rcl remaps ``((contract topic, real topic), ...)`` for a node that watches a team.

    A node that subscribes every robot's contract topics by their full names (the
    visualizer, a team-level monitor) follows the followers' remaps with these fully
    qualified rules: each acts on exactly one topic of that node.

    Parameters
    ----------
    topics : dict
        ``{robot: {contract name: real topic}}`` (:func:`team_topics`).
    names : sequence of str
        Contract names to follow (``('pose',)``, ``('pose', 'wheel_voltages')``).

    """
    return tuple((contract.BY_NAME[name].of(robot), real)
                 for robot, by_name in topics.items() for name in names
                 if (real := by_name.get(name)) is not None
                 and real != contract.BY_NAME[name].of(robot))
