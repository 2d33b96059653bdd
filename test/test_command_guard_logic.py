"""
Issue #19 item 3: the robot's command guard decides without ROS (supervision/command_guard.py).

Times are integer nanoseconds: ``now`` on the node clock (stamps), ``steady`` on the
steady clock (time-outs, slew limit).  The tests drive both by hand.
"""

from pathlib import Path

import numpy as np
import pytest

from wmr_formation_ros.interface.diagnostics import ERROR, OK, WARN
from wmr_formation_ros.supervision.command_guard import (check_command, check_guard_parameters,
                                                         CommandError, CommandGuard, GuardLimits,
                                                         GuardState, Reject, THROTTLE_S, UPPER,
                                                         WHEEL_JOINTS)

MS = 1_000_000
S = 1_000_000_000
T0 = 1_700_000_000 * S   # node clock at the start (a wall-clock time)
VIEW = {'input': 'stamped', 'joint_names': list(WHEEL_JOINTS), 'command_timeout': 0.1,
        'max_command_age': 0.1, 'max_future_stamp': 0.25, 'slew_rate': 400.0,
        'voltage_limit': 24.0, 'rate': 100.0}


def make(**changes):
    """Return a guard with VIEW's limits (``changes`` override), started at steady time 0."""
    return CommandGuard(GuardLimits.from_view({**VIEW, **changes}), WHEEL_JOINTS, 0)


class Clock:
    """Node clock and steady clock advancing together (ns)."""

    def __init__(self):
        self.steady = 0

    @property
    def now(self):
        return T0 + self.steady

    def advance(self, ns):
        self.steady += ns


def send(guard, clock, u, age_ns=0, **kwargs):
    """Send ``u`` stamped ``age_ns`` before now; return the output (None if rejected)."""
    return guard.on_command(clock.now - age_ns, u, clock.now, clock.steady, **kwargs)


def test_a_fresh_command_passes_at_once_when_within_the_slew_limit():
    g, c = make(), Clock()
    c.advance(10 * MS)   # 4 V allowed since the start
    out = send(g, c, [3.0, -2.5], age_ns=20 * MS)
    assert out.u.tolist() == [3.0, -2.5] and not out.slew_limited and not out.clamped
    assert g.state is GuardState.PASSING and g.counts['accepted'] == 1
    assert g.last_age_ns == 20 * MS


def test_the_output_moves_at_most_slew_rate_between_outputs_and_ticks_reach_the_target():
    g, c = make(slew_rate=400.0), Clock()
    c.advance(10 * MS)
    out = send(g, c, [20.0, -20.0])
    assert np.allclose(out.u, [4.0, -4.0]) and out.slew_limited   # 400 V/s x 10 ms
    outputs = []
    for _ in range(5):
        c.advance(10 * MS)
        outputs.append(g.tick(c.steady).u)
    steps = np.abs(np.diff([[4.0, -4.0]] + outputs, axis=0))
    assert steps.max() <= 4.0 + 1e-12
    assert outputs[-1].tolist() == [20.0, -20.0]   # reached exactly, then held
    assert g.counts['slew_limited'] == 4


def test_every_output_is_clamped_to_the_voltage_limit():
    g, c = make(voltage_limit=12.0, slew_rate=1e6), Clock()
    c.advance(10 * MS)
    out = send(g, c, [100.0, -13.0])
    assert out.u.tolist() == [12.0, -12.0] and out.clamped
    c.advance(10 * MS)
    assert g.tick(c.steady).u.tolist() == [12.0, -12.0]
    assert g.counts['clamped'] == 1


def test_a_time_out_outputs_zero_at_once_not_ramped_down():
    g, c = make(slew_rate=400.0), Clock()
    c.advance(100 * MS)
    assert send(g, c, [20.0, 20.0]).u.tolist() == [20.0, 20.0]
    c.advance(100 * MS - 1)
    assert g.tick(c.steady).u.tolist() == [20.0, 20.0]   # 1 ns before the time-out: held
    c.advance(1)
    out = g.tick(c.steady)   # a slew-limited ramp would allow only 0.0004 V here
    assert out.u.tolist() == [0.0, 0.0]
    assert g.state is GuardState.TIMED_OUT and g.level() == ERROR
    assert g.counts['timeouts'] == 1
    assert any(level == 'warning' and 'time-out' in text for level, text in g.take_logs())
    c.advance(10 * MS)
    assert g.tick(c.steady).u.tolist() == [0.0, 0.0]   # zero at every tick while timed out
    assert g.counts['timeouts'] == 1
    # the next command starts from zero under the slew limit
    c.advance(10 * MS)
    assert np.allclose(send(g, c, [20.0, 20.0]).u, [4.0, 4.0])
    assert g.state is GuardState.PASSING


def test_stale_commands_are_dropped_and_do_not_refresh_the_time_out():
    g, c = make(), Clock()
    c.advance(50 * MS)
    send(g, c, [1.0, 1.0])
    accepted_at = c.steady
    for _ in range(30):   # a burst of late commands, e.g. after a Wi-Fi stall
        c.advance(2 * MS)
        assert send(g, c, [9.0, 9.0], age_ns=150 * MS) is None
        assert g.output.tolist() == [1.0, 1.0]   # the previous command holds
    assert g.counts['stale'] == 30 and g.counts['accepted'] == 1
    c.steady = accepted_at + 100 * MS
    assert g.tick(c.steady).u.tolist() == [0.0, 0.0]   # timed out from the last accepted
    assert g.state is GuardState.TIMED_OUT


def test_a_command_exactly_max_command_age_old_is_accepted_one_ns_more_is_stale():
    g, c = make(), Clock()
    c.advance(50 * MS)
    assert send(g, c, [1.0, 1.0], age_ns=100 * MS) is not None
    c.advance(MS)
    assert send(g, c, [1.0, 1.0], age_ns=100 * MS + 1) is None
    assert g.counts['stale'] == 1


def test_a_stamp_not_after_the_last_accepted_one_is_out_of_order():
    g, c = make(), Clock()
    c.advance(50 * MS)
    stamp = c.now
    g.on_command(stamp, [1.0, 1.0], c.now, c.steady)
    c.advance(5 * MS)
    assert g.on_command(stamp, [2.0, 2.0], c.now, c.steady) is None           # repeated
    assert g.on_command(stamp - MS, [2.0, 2.0], c.now, c.steady) is None      # older
    assert g.counts['out_of_order'] == 2 and g.output.tolist() == [1.0, 1.0]
    assert g.on_command(stamp + 1, [2.0, 2.0], c.now, c.steady).u.tolist() == [2.0, 2.0]


def test_a_stamp_beyond_max_future_stamp_is_rejected():
    g, c = make(max_future_stamp=0.25), Clock()
    c.advance(50 * MS)
    assert send(g, c, [1.0, 1.0], age_ns=-250 * MS) is not None   # at the tolerance
    c.advance(MS)
    assert send(g, c, [2.0, 2.0], age_ns=-(250 * MS + 1)) is None
    assert g.counts['future'] == 1
    assert 'synchronised' in g.take_logs()[0][1]


@pytest.mark.parametrize('kwargs, kind', [
    ({'values': [float('nan'), 1.0]}, Reject.NON_FINITE),
    ({'values': [1.0, float('inf')]}, Reject.NON_FINITE),
    ({'values': [1.0]}, Reject.MALFORMED),
    ({'values': [1.0, 2.0, 3.0]}, Reject.MALFORMED),
    ({'values': [1.0, 2.0], 'names': ['left_wheel_joint', 'right_wheel_joint']},
     Reject.MALFORMED),
    ({'values': [1.0, 2.0], 'names': ['right_wheel_joint']}, Reject.MALFORMED),
    ({'values': [1.0, 2.0], 'names': list(WHEEL_JOINTS), 'velocity': [0.1, 0.2]},
     Reject.MALFORMED),
])
def test_a_broken_command_is_rejected_and_brakes_at_once(kwargs, kind):
    g, c = make(), Clock()
    c.advance(50 * MS)
    send(g, c, [10.0, -10.0])
    c.advance(MS)
    values = kwargs.pop('values')
    out = send(g, c, values, **kwargs)
    assert out.u.tolist() == [0.0, 0.0]   # braking, not ramped, not the bad values
    assert g.counts[kind.value] == 1 and g.state is GuardState.BRAKING
    assert g.level() == ERROR
    c.advance(10 * MS)
    assert g.tick(c.steady).u.tolist() == [0.0, 0.0]   # held at zero
    c.advance(10 * MS)
    assert np.allclose(send(g, c, [10.0, -10.0]).u, [4.0, -4.0])   # back, under the slew


def test_check_command_names_the_reason():
    assert check_command([1.0, 2.0], list(WHEEL_JOINTS)) is None
    assert check_command([1.0, 2.0]) is None   # unstamped: no names
    kind, reason = check_command([1.0, 2.0], ['a', 'b'])
    assert kind is Reject.MALFORMED and "['a', 'b']" in reason
    kind, reason = check_command([1.0, 2.0], list(WHEEL_JOINTS), position=[0.0, 0.0])
    assert kind is Reject.MALFORMED and 'joint state' in reason


def test_unstamped_input_has_only_the_receive_time_time_out():
    g, c = make(), Clock()
    c.advance(50 * MS)
    assert g.on_command(None, [1.0, 1.0], c.now, c.steady).u.tolist() == [1.0, 1.0]
    c.advance(MS)   # nothing to compare: an arbitrarily late command passes
    assert g.on_command(None, [1.2, 1.2], c.now, c.steady).u.tolist() == [1.2, 1.2]
    c.advance(100 * MS)
    assert g.tick(c.steady).u.tolist() == [0.0, 0.0]


def test_before_the_first_command_the_output_is_zero():
    g, c = make(), Clock()
    for _ in range(3):
        c.advance(10 * MS)
        assert g.tick(c.steady).u.tolist() == [0.0, 0.0]
    assert g.state is GuardState.WAITING and g.level() == OK
    assert g.silent_ns(c.steady) is None and g.counts['timeouts'] == 0


def test_rejections_are_logged_once_per_burst_then_throttled():
    g, c = make(), Clock()
    c.advance(50 * MS)
    send(g, c, [1.0, 1.0])
    for _ in range(100):
        c.advance(MS)
        send(g, c, [9.0, 9.0], age_ns=S)
    warnings = [t for level, t in g.take_logs() if level == 'warning']
    assert len(warnings) == 1 and 'stale' in warnings[0]
    c.advance(int(THROTTLE_S * S))
    send(g, c, [9.0, 9.0], age_ns=S)
    assert len(g.take_logs()) == 1   # again after the throttle period
    send(g, c, [1.0, 1.0])
    assert any('after 101 rejected' in t for _level, t in g.take_logs())
    assert g.rejected() == 101 and g.level(rejected_since=1) == WARN


def test_a_state_change_is_reported_once():
    g, c = make(), Clock()
    c.advance(10 * MS)
    send(g, c, [1.0, 1.0])
    assert g.take_state_change() and not g.take_state_change()
    send(g, c, [1.0, 1.0], age_ns=-1)   # same state
    assert not g.take_state_change()


@pytest.mark.parametrize('name, value', [
    ('command_timeout', 0.0), ('command_timeout', float('nan')),
    ('command_timeout', UPPER['command_timeout'] * 2), ('max_command_age', -0.1),
    ('max_future_stamp', -1e-3), ('slew_rate', 0.0), ('voltage_limit', 0.0),
    ('voltage_limit', 100.0), ('rate', 0.0), ('input', 'both'),
    ('joint_names', ['right_wheel_joint']), ('joint_names', ['a', 'a']),
    ('joint_names', ['a', '']),
])
def test_unusable_parameters_are_refused_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=f"'{name}'"):
        check_guard_parameters({**VIEW, name: value})


def test_the_defaults_are_usable():
    from wmr_formation_ros.nodes.command_guard import guard_specs
    view = {name: spec.default for name, spec in guard_specs().items()}
    check_guard_parameters(view)
    assert view['joint_names'] == list(WHEEL_JOINTS)
    assert all(spec.read_only for spec in guard_specs().values())


# -- the message conversion (no DDS) ------------------------------------------
def test_the_stamped_command_round_trips_through_joint_state():
    from wmr_formation_ros.ros.conversions import joint_state_to_voltages, voltages_to_joint_state
    msg = voltages_to_joint_state([1.5, -2.25], T0 + 123, WHEEL_JOINTS)
    assert list(msg.name) == list(WHEEL_JOINTS) and msg.header.frame_id == ''
    assert len(msg.position) == 0 and len(msg.velocity) == 0
    stamp, u = joint_state_to_voltages(msg, WHEEL_JOINTS)
    assert stamp == T0 + 123 and u.tolist() == [1.5, -2.25]
    msg.name = ['left_wheel_joint', 'right_wheel_joint']
    with pytest.raises(CommandError) as err:
        joint_state_to_voltages(msg, WHEEL_JOINTS)
    assert err.value.kind is Reject.MALFORMED
    msg = voltages_to_joint_state([float('nan'), 0.0], T0, WHEEL_JOINTS)
    with pytest.raises(CommandError) as err:
        joint_state_to_voltages(msg, WHEEL_JOINTS)
    assert err.value.kind is Reject.NON_FINITE


# -- the documentation -------------------------------------------------------------
def test_the_parameter_table_of_hardware_md_is_the_nodes_declaration():
    from wmr_formation_ros.nodes.command_guard import guard_specs
    text = (Path(__file__).resolve().parents[1] / 'docs' / 'hardware.md').read_text()
    section = text[text.index('## The command guard on the robot'):]
    lines = section.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith('| name | default |'))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith('|'):
            break
        cells = [c.strip().strip('`') for c in line.strip('|').split('|')]
        rows[cells[0]] = cells
    specs = guard_specs()
    assert set(rows) == set(specs)
    for name, spec in specs.items():
        default = rows[name][1].replace('`', '')
        if isinstance(spec.default, float):
            assert float(default.split()[0]) == spec.default, name
            low, high = spec.bounds
            assert f'{high:g}' in rows[name][2], name
        else:
            assert str(spec.default).replace("'", '') in default.replace("'", ''), name


def test_a_zero_command_stops_at_once_whatever_its_stamp():
    g, c = make(), Clock()
    for _ in range(20):   # up to 24 V under the slew limit
        c.advance(20 * MS)
        send(g, c, [24.0, 24.0])
    c.advance(20 * MS)
    assert send(g, c, [24.0, 24.0]).u.tolist() == [24.0, 24.0]
    last_stamp = g.last_stamp_ns
    c.advance(MS)
    # a disarm's zero stamped 0.5 s in the past (stale) and before the last command
    out = send(g, c, [0.0, 0.0], age_ns=500 * MS)
    assert out is not None and out.u.tolist() == [0.0, 0.0]   # not 8 V/period ramped
    assert g.last_stamp_ns == last_stamp   # the order of the stamps is untouched
    c.advance(20 * MS)
    out = send(g, c, [2.0, 2.0], age_ns=10 * MS)   # the next pose's command, pose-stamped
    assert out is not None and out.u.tolist() == [2.0, 2.0]
    assert send(g, c, [1.0, 1.0], age_ns=500 * MS) is None   # a stale drive is still refused
