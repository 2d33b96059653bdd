"""The documents say what the code does: the QoS table, safety bounds, diagnostics states."""

import functools
from pathlib import Path
import re

import pytest

from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.diagnostics import Mode
from wmr_formation_ros.supervision import validation as check

DOCS = Path(__file__).resolve().parents[1] / 'docs'


def _rows(text, header):
    """Cells of the markdown table whose header row starts with ``header``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith('|'):
            break
        rows.append([c.strip().strip('`') for c in line.strip('|').split('|')])
    return rows


def _qos_text(qos):
    return (f"{'reliable' if qos.reliable else 'best effort'}, "
            f"{'transient local' if qos.transient_local else 'volatile'}, "
            f'keep last {qos.depth}')


def test_the_qos_table_of_hardware_md_is_the_topic_contract():
    rows = _rows((DOCS / 'hardware.md').read_text(), '| topic | type | QoS offered |')
    documented = {name.replace('/<r>/', ''): (msgtype, qos) for name, msgtype, qos in rows}
    assert set(documented) == set(contract.BY_NAME)
    for name, topic in contract.BY_NAME.items():
        assert documented[name] == (topic.msgtype, _qos_text(topic.qos)), name


def test_the_safety_bounds_table_is_the_validation():
    rows = _rows((DOCS / 'hardware.md').read_text(), '| parameter | default | range')
    table = {name: (rng, armed) for name, _default, rng, armed in rows}
    for name, upper in check.UPPER.items():
        assert re.search(rf'0–{upper:g} ', table[name][0] + ' '), (name, table[name])
    for name in check.LOCKED_WHILE_ARMED:
        assert table[name][1] == 'refused', name


@pytest.mark.parametrize('mode', list(Mode))
def test_every_diagnostics_state_is_documented(mode):
    assert f'`{mode.value}`' in (DOCS / 'diagnostics.md').read_text()


# -- issue #19 item 6: parameter tables, CLI flags, services and topics of every doc ---------

ROOT = DOCS.parent
DOC_FILES = [ROOT / 'README.md'] + sorted(DOCS.glob('*.md'))
CELL_SPLIT = re.compile(r'(?<!\\)\|')      # a table cell ends at an unescaped |
SPAN = re.compile(r'`([^`]+)`')
FENCE = re.compile(r'^```.*?^```', re.S | re.M)


def _section(text, heading):
    """Return the text under ``heading`` (a whole line) up to the next heading as high."""
    lines = text.splitlines()
    start = lines.index(heading)
    level = len(heading) - len(heading.lstrip('#'))
    end = next((i for i in range(start + 1, len(lines))
                if lines[i].startswith('#') and
                len(lines[i]) - len(lines[i].lstrip('#')) <= level), len(lines))
    return '\n'.join(lines[start + 1:end])


def _tables(text):
    """Return every markdown table of ``text``: ``(heading above it, header, rows)``."""
    tables, heading, block = [], '', []
    for line in FENCE.sub('', text).splitlines() + ['']:
        if line.startswith('|'):
            block.append([c.strip() for c in CELL_SPLIT.split(line.strip()[1:-1])])
            continue
        if len(block) > 2 and set(''.join(block[1])) <= set('-: '):
            tables.append((heading, block[0], block[2:]))
        block = []
        if line.startswith('#'):
            heading = line
    return tables


def _spans(cell):
    """Return the code spans of ``cell``, without backticks."""
    return SPAN.findall(cell)


# ---- (a) parameter tables ----

@functools.lru_cache(maxsize=1)
def _node_specs():
    from wmr_formation_ros.nodes.command_guard import guard_specs
    from wmr_formation_ros.nodes.follower_controller import follower_specs
    from wmr_formation_ros.nodes.team_guard import team_guard_specs
    return {'follower_controller': follower_specs(), 'team_guard': team_guard_specs(),
            'command_guard': guard_specs()}


# (doc, section heading) -> (node, whether the doc says the table is complete)
NODE_PARAMETER_TABLES = {
    ('hardware.md', '### Safety parameters are bounded'): ('follower_controller', False),
    ('hardware.md', '## The team guard and the team stop'): ('team_guard', True),
    ('hardware.md', '## The command guard on the robot'): ('command_guard', True),
}
PARAMETER_HEADERS = ('parameter', 'name', 'key')   # a column of parameter names


@functools.lru_cache(maxsize=1)
def _parameter_tables():
    """Return ``(doc, heading, header, rows, column)`` of every parameter column."""
    return tuple((path.name, heading, header, rows, column)
                 for path in DOC_FILES for heading, header, rows in _tables(path.read_text())
                 for column, name in enumerate(header)
                 if name.strip('` ').lower() in PARAMETER_HEADERS)


def _names_of(cell):
    """Return the code spans of a table cell that look like parameter names."""
    return [s for s in _spans(cell) if re.fullmatch(r'[A-Za-z_][\w.]*(\.\*|\.<robot>)?', s)]


def _known_name(name):
    from wmr_formation_ros.ros.known import is_known, known_parameters
    if name.endswith('.*'):   # plant.*: some parameter under that prefix
        return any(k.startswith(name[:-1]) for k in known_parameters())
    return is_known(name.replace('<robot>', 'robot_1'))


def test_the_docs_have_parameter_tables():
    tables = {(doc, heading) for doc, heading, *_ in _parameter_tables()}
    assert set(NODE_PARAMETER_TABLES) <= tables   # the checks below look at something
    assert ('lab_file.md', '## The keys') in tables


@pytest.mark.parametrize('doc, heading, header, rows, column', _parameter_tables(),
                         ids=lambda v: v if isinstance(v, str) else '')
def test_every_parameter_in_a_parameter_table_is_declared(doc, heading, header, rows,
                                                          column):
    names = [n for row in rows for n in _names_of(row[column])]
    assert names, (doc, heading, header)
    unknown = [n for n in names if not _known_name(n)]
    assert not unknown, f'{doc} {heading}: no node declares {unknown}'
    node = NODE_PARAMETER_TABLES.get((doc, heading), (None,))[0]
    if node is not None:
        declared = _node_specs()[node]
        assert set(names) <= set(declared), \
            f'{doc} {heading}: {node} does not declare {sorted(set(names) - set(declared))}'


def _first_number(text):
    match = re.search(r'[-−]?\d+(\.\d+)?(e[+-]?\d+)?', text.replace('`', ''))
    return float(match.group(0).replace('−', '-')) if match else None


@pytest.mark.parametrize('doc, heading', [k for k, (_n, complete) in
                                          NODE_PARAMETER_TABLES.items() if complete])
def test_a_complete_parameter_table_lists_every_parameter_and_its_default(doc, heading):
    node, _complete = NODE_PARAMETER_TABLES[(doc, heading)]
    declared = _node_specs()[node]
    (header, rows), = [(h, r) for d, hd, h, r, _c in _parameter_tables()
                       if (d, hd) == (doc, heading)]
    assert header[:3] == ['name', 'default', 'range'], header
    listed = {}
    for row in rows:
        for name in _names_of(row[0]):
            listed[name] = row
    assert set(listed) == set(declared), (
        f'{doc} {heading}: missing {sorted(set(declared) - set(listed))}, '
        f'extra {sorted(set(listed) - set(declared))}')
    for name, row in listed.items():
        spec, default, bounds = declared[name], row[1], row[2]
        if spec.required:
            assert 'required' in default, name
        elif isinstance(spec.default, bool):
            assert default.strip('` ') == str(spec.default).lower(), name
        elif isinstance(spec.default, (int, float)):
            assert _first_number(default) == pytest.approx(spec.default), (name, default)
        elif isinstance(spec.default, str) and spec.default:
            assert default.strip('` ') == spec.default, (name, default)
        elif isinstance(spec.default, (list, tuple)):
            assert default.strip('` ') == f"[{', '.join(spec.default)}]", (name, default)
        span = re.fullmatch(r'`?([-−]?[\d.e+]+)`?\s*–\s*`?([\d.e+]+)`?(\s.*)?', bounds)
        if spec.bounds is not None and span:   # '0–2 s': the descriptor's range
            low, high = (float(v.replace('−', '-')) for v in span.groups()[:2])
            assert (low, high) == pytest.approx(tuple(spec.bounds)), (name, bounds)


# ---- (b) CLI flags ----

@functools.lru_cache(maxsize=1)
def _subparsers():
    from wmr_formation_ros.cli import build_parser
    parser = build_parser()
    action = next(a for a in parser._actions if a.choices and hasattr(a, '_name_parser_map'))
    return action.choices


def _commands(text):
    """Return ``(subcommand, flags)`` of every ``wmr-formation`` call of ``text``."""
    pieces = []
    for block in re.findall(r'^```[^\n]*\n(.*?)^```', text, re.S | re.M):
        logical = []
        for line in block.splitlines():
            if logical and (logical[-1].endswith('\\') or line[:1].isspace()):
                logical[-1] = logical[-1].rstrip('\\') + ' ' + line.strip()
            else:
                logical.append(line)
        pieces += logical
    pieces += SPAN.findall(FENCE.sub('', text))
    calls = []
    for piece in pieces:
        for part in re.split(r'&&|;|\$\(', piece):
            for match in re.finditer(r'wmr-formation\s+([a-z][a-z|]*)(.*)', part, re.S):
                rest = re.split(r'wmr-formation\s', match.group(2))[0]
                flags = re.findall(r'(?<![\w-])(--[a-z][a-z0-9-]*)', rest)
                calls += [(command, flags) for command in match.group(1).split('|')]
    return calls


def _all_calls():
    return [(path.name, command, flags) for path in DOC_FILES
            for command, flags in _commands(path.read_text())]


def test_the_docs_call_wmr_formation():
    calls = _all_calls()
    assert len(calls) > 50 and sum(len(f) for _d, _c, f in calls) > 100


def test_every_wmr_formation_subcommand_and_flag_in_the_docs_exists():
    commands = _subparsers()
    wrong = []
    for doc, command, flags in _all_calls():
        if command not in commands:
            wrong.append(f'{doc}: wmr-formation {command}')
            continue
        options = set(commands[command]._option_string_actions)
        wrong += [f'{doc}: wmr-formation {command} {flag}' for flag in flags
                  if flag not in options]
    assert not wrong, 'not in cli.build_parser(): ' + ', '.join(sorted(set(wrong)))


def test_every_subcommand_is_in_the_readme():
    mentioned = {command for command, _flags in _commands((ROOT / 'README.md').read_text())}
    assert set(_subparsers()) - mentioned == set()


# flags in code spans that are not wmr-formation's (other tools, the nodes' --ros-args)
FOREIGN_FLAGS = {'--ros-args', '--params-file', '--enclave', '--packages-select',
                 '--server-id', '--port', '--remap'}


def test_every_flag_in_a_code_span_is_some_subcommand_s():
    every = set(FOREIGN_FLAGS)
    for parser in _subparsers().values():
        every |= set(parser._option_string_actions)
    wrong = []
    for path in DOC_FILES:
        for span in SPAN.findall(FENCE.sub('', path.read_text())):
            if re.search(r'scripts/|\bpython|\bros2 |colcon |fastdds ', span):
                continue   # another program's flags
            wrong += [f'{path.name}: {flag}' for flag in
                      re.findall(r'(?<![\w-])(--[a-z][a-z0-9-]*)', span) if flag not in every]
    assert not wrong, wrong


# ---- (c) services and topics ----

ROBOT = re.compile(r'^/(<r>|<robot>|follower_\d+|follower_<i>|robot_?\d+)/')
ROS_NAME = re.compile(r'~?/[\w<>/|]+')
PARAMETER_SERVICES = ('describe_parameters', 'get_parameters', 'get_parameter_types',
                      'list_parameters', 'set_parameters', 'set_parameters_atomically',
                      'get_type_description')
NODES = {'follower_controller': '/<r>/follower_controller', 'command_guard': '/<r>/command_guard',
         'virtual_leader': '/virtual_leader', 'plant_simulator': '/plant_simulator',
         'team_guard': '/team_guard', 'formation_visualizer': '/formation_visualizer'}


@functools.lru_cache(maxsize=1)
def _node_services():
    """
    Return ``{node: [service name, ...]}``: what the node modules create.

    ``'~/start'`` literals (private services) and the ``contract.*_SERVICE`` names a
    module uses (the team guard's absolute ones).
    """
    import ast
    import importlib
    services = {}
    for node in NODES:
        module = importlib.import_module(f'wmr_formation_ros.nodes.{node}')
        tree = ast.parse(Path(module.__file__).read_text())
        services[node] = sorted(
            {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
             and isinstance(n.value, str) and re.fullmatch(r'~/\w+', n.value)}
            | {getattr(contract, n.attr) for n in ast.walk(tree) if isinstance(n, ast.Attribute)
               and n.attr.endswith('_SERVICE') and hasattr(contract, n.attr)})
    return services


@functools.lru_cache(maxsize=1)
def _known_services():
    known = set()
    for node, names in _node_services().items():
        known |= {name.replace('~', NODES[node]) for name in names}
        known |= {f'{NODES[node]}/{leaf}' for leaf in PARAMETER_SERVICES}
    return known


@functools.lru_cache(maxsize=1)
def _known_topics():
    from wmr_formation_ros.nodes.command_guard import OUTPUT_TOPIC
    names = {'/rosout', '/parameter_events', f'/<r>/{OUTPUT_TOPIC}'}
    for topic in contract.BY_NAME.values():
        names.add(f'/<r>/{topic.name}' if topic.per_robot else topic.name)
    return names


def test_the_services_are_collected_from_the_nodes():
    services = _known_services()
    assert {'/<r>/follower_controller/arm', '/<r>/follower_controller/disarm',
            '/virtual_leader/start', '/virtual_leader/pause', '/virtual_leader/reset',
            '/plant_simulator/start', '/team/stop', '/team/release'} <= services
    assert '/virtual_leader/arm' not in services


def _expand(name, namespace=''):
    """Return the full, robot-normalised names of ``name`` (``a|b`` in the last segment)."""
    if not name.startswith(('/', '~')):
        name = f'{namespace}/{name}'
    head, _, tail = name.rpartition('/')
    return [ROBOT.sub('/<r>/', f'{head}/{leaf}') for leaf in tail.split('|')]


def _resolves(name, namespace=''):
    topics, services = _known_topics(), _known_services()
    nodes = set(NODES.values())
    if ROBOT.match(name.rstrip('/') + '/') and name.count('/') == 1:
        return True   # a robot's namespace
    for full in _expand(name, namespace):
        if full.startswith('~/'):
            if not any(s.endswith(full[1:]) for s in services):
                return False
        elif full not in topics | services | nodes:
            return False
    return True


# (doc, section): every name-like code span in it is a topic, a service or a node
NAME_SECTIONS = [
    ('README.md', '### Topic contract'),
    ('README.md', '### Safety'),
    ('hardware.md', "## What a robot's driver must do"),
    ('hardware.md', '### Arming (issue #14)'),
    ('hardware.md', '## QoS: offered / requested'),
    ('hardware.md', '## Stopping and resuming (issue #19)'),
    ('hardware.md', '### Operating a team without the `ros2` CLI'),
    ('hardware.md', '## Topic contract (QoS offered)'),
    ('hardware.md', '## The team guard and the team stop'),
    ('hardware.md', '## The command guard on the robot'),
    ('diagnostics.md', '# Follower diagnostics interface'),
    ('running_nodes.md', '### From the development venv'),
    ('security.md', '### What each node publishes and subscribes'),
    ('multi_machine.md', '## QoS over Wi-Fi'),
]
# names of other packages a section mentions (ros2_control, a mocap)
FOREIGN_NAMES = {'~/commands', '/<r>/<controller>/commands', '/vrpn_mocap/<body>/pose'}


@pytest.mark.parametrize('doc, heading', NAME_SECTIONS)
def test_every_topic_and_service_of_a_list_exists(doc, heading):
    path = ROOT / doc if doc == 'README.md' else DOCS / doc
    text = FENCE.sub('', _section(path.read_text(), heading))
    names = [s for s in SPAN.findall(text) if ROS_NAME.fullmatch(s)]
    assert names, (doc, heading)
    wrong = [n for n in names if n not in FOREIGN_NAMES and not _resolves(n)]
    assert not wrong, f'{doc} {heading}: no node publishes, subscribes or serves {wrong}'


def test_the_security_policy_names_real_topics_and_services():
    text = _section((DOCS / 'security.md').read_text(), '### Policy excerpt (follower_1)')
    profiles = re.findall(r'<profile ns="([^"]*)" node="([^"]*)">(.*?)</profile>', text, re.S)
    assert {node for _ns, node, _b in profiles} >= {'follower_controller', 'virtual_leader',
                                                    'team_guard', 'command_guard'}
    wrong = []
    for ns, node, body in profiles:
        namespace = ns.rstrip('/')
        for name in re.findall(r'<topic>([^<]+)</topic>', body):
            if not _resolves(name, namespace) or _expand(name, namespace)[0] in \
                    _known_services():
                wrong.append(f'{node}: topic {name}')
        for name in re.findall(r'<service>([^<]+)</service>', body):
            full = name.replace('~', f'{namespace}/{node}') if name.startswith('~') else name
            if _expand(full)[0] not in _known_services():
                wrong.append(f'{node}: service {name}')
    assert not wrong, wrong


def test_the_checks_catch_a_name_that_does_not_exist():
    # a flag, a subcommand, a topic, a service, a parameter that no code has
    commands = _subparsers()
    (command, flags), = _commands('`wmr-formation run --no-simulator --domain-idd 3`')
    assert command == 'run' and '--domain-idd' not in commands['run']._option_string_actions
    assert flags == ['--no-simulator', '--domain-idd']
    assert [c for c, _f in _commands('```\nwmr-formation arm|halt \\\n  --wait 2\n```')] \
        == ['arm', 'halt'] and 'halt' not in commands
    assert _resolves('/team/estop') and not _resolves('/team/e_stop')
    assert _resolves('/virtual_leader/start|pause') and not _resolves('/virtual_leader/start|arm')
    assert _resolves('~/disarm') and not _resolves('~/unarm')
    assert _resolves('wheel_voltages_stamped', '/follower_1')
    assert not _resolves('wheel_voltage_stamped', '/follower_1')
    assert _known_name('guard.min_distance') and not _known_name('guard.min_dist')
    assert _known_name('plant.*') and not _known_name('plants.*')
