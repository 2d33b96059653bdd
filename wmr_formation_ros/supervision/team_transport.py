"""
The team transport of a simulation (issue #21): one message per step for many robots.

ROS-free rules of the two team topics (:data:`..interface.contract.TEAM_POSES`,
:data:`..interface.contract.TEAM_WHEEL_VOLTAGES`).  With the per-robot contract a
lockstep step of N followers is 1 clock + N poses + a reference to N + 1 readers + N
commands, and every delivery costs rclpy and Fast DDS ~0.1-0.25 ms of CPU
(BENCHMARKS.md, the transport floor).  With the team transport a ``follower_team``
process reads one ``/team/poses`` and one reference per step for all its followers and
answers with one ``/team/wheel_voltages`` for all of them.

A command entry of ``/team/wheel_voltages`` is two joints of one robot, right wheel
first: ``name = ('<robot>/<right joint>', '<robot>/<left joint>')``, ``effort = (u_right,
u_left)`` in volts (:func:`command_names`).  The simulator reads it with
:class:`TeamCommands`; a follower process collects its followers' commands of one
callback in a :class:`CommandBatch` and publishes them as one message.
"""


def command_names(robot, joint_names):
    """Return the two joint names of ``robot``'s command entry (right wheel first)."""
    right, left = joint_names
    return (f'{robot}/{right}', f'{robot}/{left}')


class TeamCommands:
    """
    Read ``/team/wheel_voltages`` for the simulator's robots.

    :meth:`parse` returns the commands per robot index and the problems of the entries
    it could not give to a robot.  An entry whose two names name one robot of the team
    becomes that robot's command, whatever its efforts (the simulator's command hold
    rejects a non-finite one and brakes the robot).
    """

    def __init__(self, robots):
        self.index = {robot: i for i, robot in enumerate(robots)}

    def parse(self, names, efforts):
        """Return ``(commands, problems)``: ``[(robot index, (u_r, u_l)), ...]``, ``[str]``."""
        names, efforts = list(names), list(efforts)
        commands, problems = [], []
        if len(names) != len(efforts) or len(names) % 2:
            return commands, [f'{len(names)} names and {len(efforts)} efforts: expected two '
                              'of each per robot']
        for k in range(0, len(names), 2):
            robot = names[k].rpartition('/')[0]
            other = names[k + 1].rpartition('/')[0]
            i = self.index.get(robot)
            if i is None:
                problems.append(f'entry {names[k]!r}: {robot!r} is not a robot of the team')
            elif other != robot:
                commands.append((i, ()))   # a malformed entry of a known robot brakes it
                problems.append(f'entry {names[k]!r}, {names[k + 1]!r}: not the two wheels '
                                'of one robot')
            else:
                commands.append((i, (efforts[k], efforts[k + 1])))
        return commands, problems


class CommandBatch:
    """
    The commands of a follower process's callback, published together.

    Outside :meth:`begin`/:meth:`close` (a watchdog, a service, a fault) :meth:`add`
    returns True: the caller publishes at once.
    """

    def __init__(self):
        self.names, self.efforts = [], []
        self.stamp_ns = None
        self.depth = 0

    def begin(self):
        """Start collecting (nested calls collect into the outermost batch)."""
        self.depth += 1

    def add(self, names, u, stamp_ns):
        """Add one robot's command; return whether it must be published now (no batch)."""
        self.names.extend(names)
        self.efforts.extend((float(u[0]), float(u[1])))
        stamp_ns = int(stamp_ns)
        self.stamp_ns = stamp_ns if self.stamp_ns is None else max(self.stamp_ns, stamp_ns)
        return self.depth == 0

    def close(self):
        """End a batch; return whether the outermost one ended with commands to publish."""
        self.depth = max(self.depth - 1, 0)
        return self.depth == 0 and bool(self.names)

    def take(self):
        """Return ``(names, efforts, stamp_ns)`` collected so far and start empty."""
        out = (self.names, self.efforts, self.stamp_ns)
        self.names, self.efforts, self.stamp_ns = [], [], None
        return out
