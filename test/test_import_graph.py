"""
The package's folders are its layers (issue #20): no import circle, no import upwards.

Every ``import``/``from ... import`` inside ``wmr_formation_ros`` (also the ones inside
functions: a lazy import is still a dependency) is read with :mod:`ast`, resolved to a
module of the package and checked against :data:`LAYERS`: a module may import its own
layer and the layers below it, never one above, never a neighbour of the same rank.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'wmr_formation_ros'
# lowest first; layers of the same rank may not import each other
LAYERS = {
    'core': 0,          # the paper's mathematics, the kernel, offline simulation
    'interface': 1,     # topic contract, diagnostics layout, remaps, the simulator's record
    'supervision': 2,   # every ROS-free decision of the nodes
    'records': 2,       # rosbag2 I/O without ROS, result files, figures
    'ros': 3,           # rclpy runtime, parameters and their specs, conversions, QoS
    'nodes': 4,         # the thin nodes
    'bringup': 5,       # wmr-formation run: team, processes, network, its monitor node
    'tools': 6,         # tune, robustness, identify/parity, bench, the operator commands
    'cli': 7,           # argument parsing
}


def _modules():
    mods = {}
    for path in PACKAGE.rglob('*.py'):
        parts = ('wmr_formation_ros',) + path.relative_to(PACKAGE).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        mods[name] = path
    return mods


def _imports(name, path, mods):
    """Modules of the package that module ``name`` (file ``path``) imports."""
    package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            for alias in node.names:
                full = f'{target}.{alias.name}'
                found.add(full if full in mods else target)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m in mods and m != name}


def _layer(module):
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else None


@pytest.fixture(scope='module')
def graph():
    mods = _modules()
    return {name: _imports(name, path, mods) for name, path in mods.items()}


def test_every_module_lives_in_a_layer(graph):
    loose = [m for m in graph if m != 'wmr_formation_ros' and _layer(m) not in LAYERS]
    assert not loose, f'modules outside the layers {sorted(LAYERS)}: {loose}'


def test_no_module_imports_a_higher_or_a_neighbouring_layer(graph):
    wrong = []
    for module, targets in graph.items():
        here = _layer(module)
        for target in targets:
            there = _layer(target)
            if here is None or there is None or here == there:
                continue
            if LAYERS[there] >= LAYERS[here]:
                wrong.append(f'{module} -> {target}')
    assert not wrong, 'imports upwards or sideways:\n' + '\n'.join(sorted(wrong))


def test_there_is_no_import_circle(graph):
    index, low, stack, on_stack, circles = {}, {}, [], set(), []
    counter = [0]

    def visit(v):   # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not circles, f'import circles: {circles}'


def test_the_checks_catch_a_circle_and_an_upward_import():
    graph = {'wmr_formation_ros.core.a': {'wmr_formation_ros.ros.b'},
             'wmr_formation_ros.ros.b': {'wmr_formation_ros.core.a'}}
    with pytest.raises(AssertionError, match='upwards'):
        test_no_module_imports_a_higher_or_a_neighbouring_layer(graph)
    with pytest.raises(AssertionError, match='circles'):
        test_there_is_no_import_circle(graph)
