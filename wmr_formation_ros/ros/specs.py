"""
The parameters every node declares (name -> :class:`~.parameters.Spec`), ROS-shell layer.

One home for the declarations, so that :mod:`.known` (the registry of every known
parameter) needs no import of the nodes: each node declares what its function here
returns.
"""

from dataclasses import replace

import numpy as np
from rclpy.parameter import Parameter

from .conversions import POSE_TYPES
from .parameters import BIG, shipped_specs, Spec
from ..core.leader import LEADERS
from ..core.safety import DEFAULTS as SAFETY_DEFAULTS
from ..supervision import command_guard as cg
from ..supervision import validation as check
from ..supervision.command_guard import WHEEL_JOINTS
from ..supervision.team_guard import BOUNDS, DEFAULTS
from ..supervision.validation import COMMAND_TIMEOUT

T = Parameter.Type
D, DA, B, S = T.DOUBLE, T.DOUBLE_ARRAY, T.BOOL, T.STRING


# -- follower_controller -------------------------------------------------------------
MAX_POSE_AGE = 0.1   # s, default of max_pose_age


def follower_specs():
    """Parameters of the follower controller node (name -> Spec)."""
    specs = shipped_specs('voltage_limit', 'robot', 'observer', 'rbf', 'controller', 'proposed',
                          'comparison')
    specs.update(shipped_specs('control_period', read_only=True))
    specs['world_frame'] = Spec(
        'frame_id required on poses and references (REP 105 world frame)', read_only=True)
    specs.update({
        'formation.rho': Spec('m, formation distance rho of this follower (> 0)',
                              ptype=D, required=True, bounds=(0.0, BIG)),
        'formation.theta': Spec('rad, formation angle theta of this follower (|theta| < pi/2)',
                                ptype=D, required=True, bounds=(-np.pi / 2, np.pi / 2)),
        'formation.transition_time': Spec(
            's, duration of the smooth (quintic) transition to a new formation vector',
            ptype=D, default=check.TRANSITION_TIME, bounds=_upto('formation.transition_time')),
        'lockstep': Spec('wait for a reference at least as new as each pose (simulation)',
                         ptype=B, default=False, read_only=True),
        'pose_timeout': Spec('s without a pose after which zero voltages are sent',
                             ptype=D, default=check.POSE_TIMEOUT, bounds=_upto('pose_timeout')),
        'reference_timeout': Spec(
            's: a leader reference older than this (or none for this long) is not used',
            ptype=D, default=check.REFERENCE_TIMEOUT, bounds=_upto('reference_timeout')),
        'max_future_stamp': Spec('s a stamp may be ahead of the node clock',
                                 ptype=D, default=check.MAX_FUTURE_STAMP,
                                 bounds=_upto('max_future_stamp')),
        'arm_on_start': Spec('armed at start with full authority (simulation only; on robots '
                             'call ~/arm)', ptype=B, default=False, read_only=True),
        'arm_ramp_time': Spec('s over which the voltage limit ramps up from 0 after ~/arm',
                              ptype=D, default=check.ARM_RAMP_TIME,
                              bounds=_upto('arm_ramp_time')),
        'reference_jump': Spec('m: a leader reference that jumps farther starts a smooth '
                               're-approach', ptype=D, default=check.REFERENCE_JUMP,
                               bounds=_upto('reference_jump')),
        'reapproach_speed': Spec('m/s, largest extra speed of a re-approach after arming or '
                                 'a jump', ptype=D, default=check.REAPPROACH_SPEED,
                                 bounds=_upto('reapproach_speed')),
        'resume_window': Spec('s: a fail-safe at most this long resumes (voltage ramp and '
                              're-approach); a longer one disarms (call ~/arm)', ptype=D,
                              default=check.RESUME_WINDOW, bounds=_upto('resume_window')),
        'allow_live_gain_changes': Spec('accept changes of controller, gains and model '
                                        'while armed (else refused: ~/disarm first)',
                                        ptype=B, default=False, read_only=True),
        'quaternion_tolerance': Spec('allowed | |q| - 1 | of an orientation quaternion',
                                     ptype=D, default=check.QUATERNION_TOLERANCE,
                                     bounds=(0.0, 1.0)),
        'hardware_voltage_limit': Spec('V, what the motor drivers accept; voltage_limit <= it',
                                       ptype=D, default=check.HARDWARE_VOLTAGE_LIMIT,
                                       read_only=True, bounds=_upto('hardware_voltage_limit')),
        'pose_type': Spec('message type of the pose input: ' + ' | '.join(POSE_TYPES)
                          + ' (Odometry and PoseWithCovarianceStamped: their pose is used)',
                          ptype=S, default=POSE_TYPES[0], read_only=True,
                          constraints='one of: ' + ', '.join(POSE_TYPES)),
        'max_pose_age': Spec('s: warn on /diagnostics when the median |age| (node clock minus '
                             'stamp) of the poses of the last second exceeds this',
                             ptype=D, default=MAX_POSE_AGE, bounds=(0.0, BIG)),
        'allow_condition_55_violation': Spec(
            'run gains that violate condition (55) with a warning instead of refusing them',
            ptype=B, default=False),
        'state_record_dir': Spec(
            'directory where the node writes <robot>.npy, every controller_state row it '
            'produced, at exit (simulation runs: the bringup reads it instead of '
            'subscribing to controller_state every step); empty = none',
            ptype=S, default='', read_only=True),
        'joint_names': Spec('names of wheel_voltages_stamped (right wheel joint first): what '
                            "the robot's command_guard expects",
                            ptype=Parameter.Type.STRING_ARRAY, default=list(WHEEL_JOINTS),
                            read_only=True),
    })
    specs['voltage_limit'] = replace(specs['voltage_limit'], bounds=_upto('voltage_limit'))
    specs.update(safety_specs())
    return specs


_SAFETY_TEXTS = {   # core.safety validates the values (the error names the parameter)
    'safety.enabled': 'run the safety filter between robots and against the arena walls '
                      '(issue #22; off in the paper variant)',
    'safety.min_distance': 'm, D: least centre-to-centre distance to every neighbour',
    'safety.lookahead': 'm, l: the protected point lies this far ahead of the axle centre',
    'safety.rate': '1/s, lambda of the barrier (h_dd + 2 lambda h_d + lambda^2 h >= 0)',
    'safety.share': '(0, 1]: the part of each pair constraint this robot takes (0.5: every '
                    'robot filters; 1: the neighbours may not)',
    'safety.wall_distance': 'm, least distance of the axle centre from a wall of safety.arena',
    'safety.arena': 'm, [x_min, x_max, y_min, y_max] of the walls; empty = none',
    'safety.tracker_alpha': 'alpha gain of the tracker of each neighbour (0, 1]',
    'safety.tracker_beta': 'beta gain of the tracker of each neighbour (0, 2]',
    'safety.range': 'm: neighbours farther than this are ignored; an unknown (stale or '
                    'rejected) neighbour within it makes the follower fail safe',
    'safety.sidestep': '>= 0: right-hand tie-break of the filter (a head-on pair turns '
                       'aside instead of stopping); 0 = none',
    'safety.hold_adaptation': 'pause the adaptive laws in the period after one whose command '
                              'the filter changed (anti-windup)',
}
_SAFETY_BOUNDS = {'safety.min_distance': (0.0, 100.0), 'safety.lookahead': (0.0, 10.0),
                  'safety.rate': (0.0, 100.0), 'safety.share': (0.0, 1.0),
                  'safety.wall_distance': (0.0, 100.0), 'safety.tracker_alpha': (0.0, 1.0),
                  'safety.tracker_beta': (0.0, 2.0), 'safety.range': (0.0, 1.0e6),
                  'safety.sidestep': (0.0, 10.0)}


def safety_specs():
    """
    Return the follower's ``safety.*`` and ``formation.changes.*`` parameters (issue #22).

    All read-only: the neighbour subscriptions and the filter are set up at start.
    """
    specs = {}
    for name, default in SAFETY_DEFAULTS.items():
        ptype = B if isinstance(default, bool) else (DA if isinstance(default, list) else D)
        text = _SAFETY_TEXTS.get(name, f'{name} of the safety filter (core.safety)')
        specs[name] = Spec(text, ptype=ptype, default=default, read_only=True,
                           bounds=_SAFETY_BOUNDS.get(name))
    specs['safety.neighbours'] = Spec(
        "the robots (namespaces) whose contract poses this follower's filter hears (its own "
        'name is skipped: one list serves a team); empty = no neighbours (walls only)',
        ptype=T.STRING_ARRAY, default=[],
        read_only=True)
    for key, text in (('time', 's of leader time at which change k starts (ascending)'),
                      ('rho', 'm, formation distance rho of change k'),
                      ('theta', 'rad, formation angle theta of change k')):
        specs[f'formation.changes.{key}'] = Spec(
            f'{text}; same length as the other formation.changes.* (empty = no scheduled '
            'change; each follows formation.transition_time)', ptype=DA, default=[],
            read_only=True)
    return specs


def _upto(name):
    """Descriptor range ``[0, upper bound]`` of a safety parameter."""
    return (0.0, check.UPPER[name])


# -- plant_simulator -----------------------------------------------------------------
def simulator_specs():
    """Parameters declared before ``robots`` is known."""
    specs = shipped_specs('control_period', 'voltage_limit', 'robot', 'plant', 'sensor',
                          read_only=True)
    specs.update({
        'world_frame': Spec('frame_id of the published poses', read_only=True),
        'robots': Spec('names of the simulated robots (topic prefixes)',
                       ptype=Parameter.Type.STRING_ARRAY, required=True, read_only=True),
        'mode': Spec('realtime (wall clock) | lockstep (publishes /clock, waits for voltages)',
                     ptype=S, default='realtime', read_only=True,
                     constraints='one of: realtime, lockstep'),
        'rate': Spec('Hz, integration and publishing rate in realtime mode', ptype=D,
                     default=50.0, bounds=(1e-3, BIG), read_only=True),
        'duration': Spec('s of simulated time after which the node exits; 0 = forever',
                         ptype=D, default=0.0, bounds=(0.0, BIG), read_only=True),
        'record_path': Spec('.npz file written at the end of the run; empty = no record',
                            ptype=S, default='', read_only=True),
        'autostart': Spec('lockstep: take step 0 as soon as the team is connected; false = '
                          'wait for a call of ~/start (e.g. until a recorder is ready)',
                          ptype=Parameter.Type.BOOL, default=True, read_only=True),
        'lockstep_timeout': Spec('s of wall time to wait for the voltages of a step',
                                 ptype=D, default=5.0, bounds=(0.0, BIG)),
        'lockstep_give_up': Spec('s of wall time a follower may stay without answering (over '
                                 'held steps), or the team take to connect, before the '
                                 'lockstep run ends (exit status 3); 0 = hold for ever',
                                 ptype=D, default=30.0, bounds=(0.0, BIG), read_only=True),
        'command_timeout': Spec('s without a voltage command after which a robot brakes '
                                '(realtime mode; > 0)', ptype=D, default=COMMAND_TIMEOUT,
                                bounds=(0.0, BIG), read_only=True),
        'stats_path': Spec('realtime: JSON file of loop latencies and missed control periods '
                           'written at the end; empty = none', ptype=S, default='',
                           read_only=True),
        'stats_skip': Spec('s left out of the statistics after every robot answered once',
                           ptype=D,
                           default=2.0, bounds=(0.0, BIG), read_only=True),
    })
    return specs


# -- formation_visualizer ------------------------------------------------------------
def visualizer_specs():
    """Parameters of the visualizer node."""
    DA = Parameter.Type.DOUBLE_ARRAY
    return {
        'world_frame': Spec('frame_id of the markers (REP 105 world frame)', read_only=True),
        'robots': Spec('names of the robots (topic prefixes)', ptype=Parameter.Type.STRING_ARRAY,
                       required=True, read_only=True),
        'formation_rho': Spec('m, rho of each robot, in the order of robots', ptype=DA,
                              required=True, read_only=True),
        'formation_theta': Spec('rad, theta of each robot, in the order of robots', ptype=DA,
                                required=True, read_only=True),
        'source': Spec('ground_truth (simulation) | pose (hardware)', ptype=Parameter.Type.STRING,
                       default='ground_truth', read_only=True),
        'trail_length': Spec('positions kept per trail', ptype=Parameter.Type.INTEGER,
                             default=2000, bounds=(1, 10 ** 7), read_only=True),
        'rate': Spec('Hz, marker publishing rate (wall clock)', ptype=Parameter.Type.DOUBLE,
                     default=10.0, bounds=(1e-3, BIG), read_only=True),
    }


# -- command_guard -------------------------------------------------------------------
def guard_specs():
    """Parameters of the command guard node (name -> Spec); all read-only."""
    def upto(name, low=0.0):
        return (low, cg.UPPER[name])
    return {
        'input': Spec('command input: stamped (wheel_voltages_stamped, JointState: stale '
                      'commands are rejected by their stamp) | unstamped (wheel_voltages, '
                      'Float64MultiArray: only the receive-time time-out applies)',
                      ptype=T.STRING, default=cg.INPUTS[0], read_only=True,
                      constraints='one of: ' + ', '.join(cg.INPUTS)),
        'joint_names': Spec('names a stamped command must carry, right wheel joint first '
                            '(others are rejected)', ptype=T.STRING_ARRAY,
                            default=list(cg.WHEEL_JOINTS), read_only=True),
        'command_timeout': Spec('s without an accepted command after which the output is '
                                'zero (at once, not ramped)', ptype=T.DOUBLE,
                                default=cg.COMMAND_TIMEOUT, bounds=upto('command_timeout'),
                                read_only=True),
        'max_command_age': Spec('s: a stamped command older than this (node clock minus '
                                'stamp) is rejected as stale', ptype=T.DOUBLE,
                                default=cg.MAX_COMMAND_AGE, bounds=upto('max_command_age'),
                                read_only=True),
        'max_future_stamp': Spec('s a stamp may be ahead of the node clock', ptype=T.DOUBLE,
                                 default=check.MAX_FUTURE_STAMP,
                                 bounds=upto('max_future_stamp'), read_only=True),
        'slew_rate': Spec('V/s, largest rate of change of the output voltage',
                          ptype=T.DOUBLE, default=cg.SLEW_RATE, bounds=upto('slew_rate'),
                          read_only=True),
        'voltage_limit': Spec('V, hard limit |u| <= voltage_limit of every output',
                              ptype=T.DOUBLE, default=check.HARDWARE_VOLTAGE_LIMIT,
                              bounds=upto('voltage_limit'), read_only=True),
        'rate': Spec('Hz, the guard loop: time-out check and output stream', ptype=T.DOUBLE,
                     default=cg.RATE, bounds=upto('rate'), read_only=True),
    }


# -- team_guard ----------------------------------------------------------------------
_TEXTS = {
    'guard.arena_margin': 'm, the allowed area is arena.x x arena.y grown by this '
                          '(negative: shrunk, a keep-out band along the edges)',
    'guard.min_distance': 'm, two robots closer than this stop the team; 0 = off',
    'guard.max_speed': 'm/s, fastest plausible robot: a pose farther than max_speed * dt + '
                       'jump_tolerance from the previous one is a jump (swapped rigid body)',
    'guard.jump_tolerance': 'm, added to max_speed * dt in the jump check',
    'guard.max_z': 'm, |z| of a pose above this stops the team (lifted robot, wrong body)',
    'guard.max_tilt': 'rad, tilt of a pose (angle of its up axis from the vertical, at least '
                      '|roll| and |pitch|) above this stops the team; pi = off',
    'guard.pose_timeout': 's without a pose of a robot (since the start before the first '
                          'one) after which the team stops',
    'guard.command_timeout': 's without wheel_voltages from a follower that had published '
                             '(it crashed) after which the team stops',
    'heartbeat_timeout': 's without a message on /team/heartbeat after which the team stops; '
                         '0 = off',
}


def team_guard_specs():
    """Parameters of the team guard node (name -> Spec); all read-only."""
    specs = {
        'robots': Spec('names of the robots (namespaces) the guard watches',
                       ptype=Parameter.Type.STRING_ARRAY, required=True, read_only=True),
        'arena.x': Spec('m, [min, max] of the arena in the world frame', ptype=DA,
                        required=True, read_only=True),
        'arena.y': Spec('m, [min, max] of the arena in the world frame', ptype=DA,
                        required=True, read_only=True),
        'world_frame': Spec('frame_id required on poses (REP 105 world frame)',
                            read_only=True),
        'pose_type': Spec('message type of the pose inputs: ' + ' | '.join(POSE_TYPES),
                          ptype=S, default=POSE_TYPES[0], read_only=True,
                          constraints='one of: ' + ', '.join(POSE_TYPES)),
        'quaternion_tolerance': Spec('allowed | |q| - 1 | of an orientation quaternion',
                                     ptype=D, default=check.QUATERNION_TOLERANCE,
                                     bounds=(0.0, 1.0), read_only=True),
        'start_stopped': Spec('start with the team stop latched (a restarted guard never '
                              'releases a stop by itself; call /team/release)', ptype=B,
                              default=True, read_only=True),
    }
    for name, default in DEFAULTS.items():
        specs[name] = Spec(_TEXTS[name], ptype=D, default=default, bounds=BOUNDS[name],
                           read_only=True)
    return specs


# -- virtual_leader ------------------------------------------------------------------
READY_TIMEOUT = 30.0   # s, default of ready_timeout


# Keys read by core.leader.build_leader for each leader type: (type, default, text).
LEADER_KEYS = {
    'open_loop_wmr': {
        'leader.u_ad': (DA, None, 'V, constant (right, left) voltages of the open-loop WMR'),
        'leader.initial_pose': (DA, [0.0, 0.0, 0.0], 'initial leader pose (x m, y m, phi rad)'),
    },
    'excitation_wmr': {   # core.leader.ExcitationWMRLeader: chirps on u_ad, for identification
        'leader.u_ad': (DA, None, 'V, mean (right, left) voltages of the open-loop WMR'),
        'leader.initial_pose': (DA, [0.0, 0.0, 0.0], 'initial leader pose (x m, y m, phi rad)'),
        'leader.excitation_amplitude': (DA, None, 'V, chirp amplitudes (common, differential)'),
        'leader.excitation_band': (DA, None, 'Hz, chirp band (f_0, f_1)'),
        'leader.excitation_period': (D, None, 's, duration of one sweep (repeats)'),
        'leader.excitation_hold': (D, 0.02, 's, zero-order hold of the leader voltage'),
    },
    'epitrochoid': {
        'leader.center': (DA, None, 'm, centre (x_g, y_g) of eq. (59)'),
        'leader.radii': (DA, None, 'm, radii (R_0, R_1) of eq. (59)'),
        'leader.omega': (D, None, 'rad/s, angular rate omega_0 of eq. (59)'),
        'leader.harmonic': (D, 4.0, 'harmonic factor of the R_1 term of eq. (59)'),
    },
    'line': {
        'leader.start': (DA, None, 'm, start point (x, y)'),
        'leader.heading': (D, None, 'rad, direction of travel'),
        'leader.speed': (D, None, 'm/s, constant speed'),
    },
    'waypoints': {   # core.leader.WaypointLeader: closed periodic spline through the points
        'leader.waypoints': (DA, None, 'm, closed loop [x1, y1, x2, y2, ...] (>= 3 points)'),
        'leader.speed': (D, None, 'm/s, travel speed (knots spaced by chord length / speed)'),
    },
    'figure_eight': {
        'leader.center': (DA, None, 'm, centre (x, y) of the lemniscate'),
        'leader.amplitude': (D, None, 'm, half width A of the lemniscate'),
        'leader.omega': (D, None, 'rad/s, angular rate'),
    },
}


def leader_specs():
    """Parameters every leader declares (the type-specific ones come later)."""
    specs = shipped_specs('robot', 'plant.dt', 'plant.integrator', 'control_period',
                          read_only=True)
    specs.update({
        'world_frame': Spec('frame_id of the published reference', read_only=True),
        'leader.type': Spec(f'trajectory type: {" | ".join(LEADERS)}', ptype=S, required=True,
                            read_only=True),
        'leader.speed_excitation': Spec('relative amplitude (< 1) of a multisine on a curve '
                                        "leader's speed along its path (identification "
                                        'runs); 0 = off', ptype=D, default=0.0,
                                        bounds=(0.0, 0.95), read_only=True),
        'leader.speed_excitation_band': Spec('Hz, [f0, f1] of the speed multisine', ptype=DA,
                                             default=[0.05, 1.0], read_only=True),
        'leader.speed_excitation_tones': Spec('number of tones of the speed multisine',
                                              ptype=Parameter.Type.INTEGER, default=8,
                                              read_only=True),
        'leader.stop_at': Spec('s of leader time at which a curve leader slows down smoothly '
                               'and stands still; negative = never', ptype=D, default=-1.0,
                               read_only=True),
        'leader.stop_ramp': Spec('s, duration of that smooth stop', ptype=D, default=2.0,
                                 bounds=(1e-3, BIG), read_only=True),
        'rate': Spec('Hz, publishing rate in real time', ptype=D, default=50.0,
                     bounds=(1e-3, BIG), read_only=True),
        'autostart': Spec('start moving as soon as the node is up (else call ~/start)',
                          ptype=Parameter.Type.BOOL, default=True, read_only=True),
        'lockstep': Spec('one reference per /clock tick at the clock time (needs use_sim_time)',
                         ptype=Parameter.Type.BOOL, default=False, read_only=True),
        'wait_for_team': Spec('real time + autostart: hold the initial reference until every '
                              'follower of robots reports ready on /diagnostics',
                              ptype=Parameter.Type.BOOL, default=True, read_only=True),
        'ready_timeout': Spec('s to wait for the team before an error names the followers '
                              'still missing (the leader keeps holding)', ptype=D,
                              default=READY_TIMEOUT, bounds=(0.0, BIG), read_only=True),
        'pause_on_follower_stop': Spec('real time: pause when a controlling follower of robots '
                                       '(every follower if robots is unset) fails safe, '
                                       'disarms or faults; ~/start goes on',
                                       ptype=Parameter.Type.BOOL, default=True,
                                       read_only=True),
    })
    return specs


def team_specs(required=True):
    """Parameters of the team a real-time leader watches (``robots``, the scenario's ``/**``)."""
    spec = Spec('names of the followers (namespaces) the leader waits for and watches',
                ptype=Parameter.Type.STRING_ARRAY, read_only=True,
                **({'required': True} if required else {'default': []}))
    return {'robots': spec}


def type_specs(kind):
    """Parameters of leader type ``kind``; raises ValueError for an unknown type."""
    if kind not in LEADER_KEYS:
        raise ValueError(f"parameter 'leader.type' must be one of {LEADERS}, not {kind!r}")
    return {name: Spec(text, ptype=ptype, default=default, required=default is None,
                       read_only=True)
            for name, (ptype, default, text) in LEADER_KEYS[kind].items()}
