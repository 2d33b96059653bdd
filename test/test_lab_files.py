"""Files a lab loads into its own tools: the ros2_control example and the Foxglove layout."""

import json
from pathlib import Path
import re

from wmr_formation_ros.core.config import load_parameter_files
from wmr_formation_ros.interface.contract import robot_topics
from wmr_formation_ros.interface.diagnostics import INDEX, status_name
from wmr_formation_ros.nodes.formation_visualizer import TOPIC as MARKERS
import yaml

ROOT = Path(__file__).resolve().parents[1]


def _sections(path):
    return {name.rsplit('/', 1)[-1]: body['ros__parameters']
            for name, body in yaml.safe_load(path.read_text()).items()}


def test_ros2_control_example_drives_right_then_left_wheel_as_documented():
    sections = _sections(ROOT / 'config' / 'ros2_control_example.yaml')
    manager = sections['controller_manager']
    controllers = {name: c['type'] for name, c in manager.items() if isinstance(c, dict)}
    forward = [n for n, t in controllers.items()
               if t == 'forward_command_controller/ForwardCommandController']
    assert len(forward) == 1
    name = forward[0]
    joints = sections[name]['joints']
    # data = [u_right, u_left] goes to joints[0], joints[1]
    assert len(joints) == 2 and 'right' in joints[0] and 'left' in joints[1]
    assert sections[name]['interface_name'] in ('voltage', 'effort')
    assert manager['update_rate'] >= 2 / _control_period()
    docs = (ROOT / 'docs' / 'hardware.md').read_text()
    assert f'-r wheel_voltages:={name}/commands' in docs


def _control_period():
    merged = load_parameter_files([ROOT / 'config' / 'paper.yaml'])
    return next(v['control_period'] for v in merged.values() if 'control_period' in v)


def _panel_ids(tree):
    if isinstance(tree, str):
        return [tree]
    return _panel_ids(tree['first']) + _panel_ids(tree['second'])


def test_foxglove_layout_reads_the_topic_contract():
    layout = json.loads((ROOT / 'foxglove' / 'formation_layout.json').read_text())
    panels = layout['configById']
    assert sorted(_panel_ids(layout['layout'])) == sorted(panels)
    scene = next(c for i, c in panels.items() if i.startswith('3D!'))
    assert scene['topics'][MARKERS]['visible'] and scene['followTf'] == 'world'
    contract = set()
    for i in range(1, 5):
        contract |= set(robot_topics(f'follower_{i}'))
    fields = {'controller_state': {INDEX['e1']: 'e1', INDEX['e2']: 'e2'},
              'wheel_voltages': {0: 'u_right', 1: 'u_left'}}
    plotted = []
    for panel_id, config in panels.items():
        if not panel_id.startswith('Plot!'):
            continue
        for path in config['paths']:
            topic, index = re.fullmatch(r'(/[\w/]+)\.data\[(\d+)\]', path['value']).groups()
            assert topic in contract, topic
            robot, kind = topic.strip('/').split('/')
            # the label says what the index holds (e1 is data[1], u_right data[0])
            assert path['label'] == f'{robot} {fields[kind][int(index)]}'
            plotted.append((kind, fields[kind][int(index)]))
    assert {'e1', 'e2', 'u_right', 'u_left'} == {f for _k, f in plotted}
    diagnostics = [c for i, c in panels.items() if i.startswith('Diagnostic')]
    assert len(diagnostics) == 2 and all(c['topicToRender'] == '/diagnostics'
                                         for c in diagnostics)
    detail = next(c for i, c in panels.items() if i.startswith('DiagnosticStatusPanel!'))
    assert detail['selectedName'] == status_name(detail['selectedHardwareId'])


def _qos_text(q):
    return (f'{"reliable" if q.reliable else "best effort"}, '
            f'{"transient local" if q.transient_local else "volatile"}')


def test_hardware_doc_qos_table_is_the_contract():
    from wmr_formation_ros.interface import contract
    text = (ROOT / 'docs' / 'hardware.md').read_text()
    table = text.split('## QoS: offered / requested', 1)[1].split('\n## ', 1)[0]
    rows = [[c.strip() for c in line.strip().strip('|').split('|')]
            for line in table.splitlines() if line.startswith('| `')]
    topics = {'/leader/reference': contract.REFERENCE, '/<r>/pose': contract.POSE,
              '/<r>/wheel_voltages': contract.WHEEL_VOLTAGES, '/clock': contract.CLOCK,
              '/diagnostics': contract.DIAGNOSTICS, '/<r>/ground_truth': contract.GROUND_TRUTH,
              '/<r>/wheel_voltages_stamped': contract.WHEEL_VOLTAGES_STAMPED,
              '/team/estop': contract.TEAM_ESTOP, '/team/heartbeat': contract.TEAM_HEARTBEAT}
    assert sorted(row[0].strip('`') for row in rows) == sorted(topics)
    for name, _by, offered, _readers, realtime, lockstep in rows:
        topic = topics[name.strip('`')]
        assert offered == _qos_text(topic.qos), name
        assert realtime == _qos_text(contract.requested(topic, False).qos), name
        assert lockstep == _qos_text(contract.requested(topic, True).qos), name
    # best effort + volatile is what every publisher can serve
    assert contract.requested(contract.REFERENCE).accepts_any
    assert not contract.requested(contract.REFERENCE, lockstep=True).accepts_any
