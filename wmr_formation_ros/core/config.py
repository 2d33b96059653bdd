"""
Load the package's ROS 2 parameter files without ROS.

The scenarios ship as ordinary ROS 2 parameter files (``config/*.yaml``) so that the
nodes load them with ``--params-file``.  The offline simulator reads the very same
files through :func:`load_parameter_files`, which applies the same rules as rcl:
files are applied in order, later values override earlier ones, ``/**`` applies to
every node and a fully qualified node name (``/follower_1/follower_controller``)
applies to that node only.  Nested YAML mappings become dotted parameter names.
"""

from pathlib import Path

import yaml

PACKAGE = 'wmr_formation_ros'
WILDCARD = '/**'


def config_dir():
    """
    Return the directory holding the shipped parameter files.

    An installed package (``colcon build`` or ``pip install .`` into an ament prefix)
    finds them through the ament index; a source checkout (``pip install -e .``)
    falls back to ``config/`` beside the Python package.
    """
    source = Path(__file__).resolve().parents[2] / 'config'
    if source.is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE)) / 'config'
    except Exception:  # noqa: B902 - ament index absent or package not registered
        return source


def resolve_config(name):
    """Resolve a shipped config name (``paper``, ``scenario_1``) or a path."""
    path = Path(name)
    if path.suffix in ('.yaml', '.yml') and path.exists():
        return path
    candidate = config_dir() / f'{name}.yaml'
    if candidate.exists():
        return candidate
    raise FileNotFoundError(f'no parameter file {name!r} (looked in {config_dir()})')


def flatten(tree, prefix=''):
    """Flatten nested mappings into dotted parameter names, as rcl does."""
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _normalize_node_key(key):
    key = str(key)
    if key == WILDCARD or key.startswith('/'):
        return key
    return '/' + key


_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)   # libyaml: ~10x faster


def load_yaml(stream):
    """``yaml.safe_load`` through libyaml when PyYAML has it (same documents, faster)."""
    return yaml.load(stream, Loader=_YAML_LOADER)


def load_parameter_files(paths):
    """Merge ROS 2 parameter files into ``{node_key: {dotted_name: value}}``."""
    merged = {}
    for path in paths:
        with open(resolve_config(path)) as stream:
            document = load_yaml(stream) or {}
        for node_key, body in document.items():
            if not isinstance(body, dict) or 'ros__parameters' not in body:
                raise ValueError(f'{path}: section {node_key!r} has no ros__parameters')
            section = merged.setdefault(_normalize_node_key(node_key), {})
            section.update(flatten(body['ros__parameters'] or {}))
    return merged


def node_parameters(merged, node_fqn):
    """Parameters one node sees: ``/**`` first, then its own section."""
    params = dict(merged.get(WILDCARD, {}))
    params.update(merged.get(node_fqn, {}))
    return params


VARIANTS = ('paper', 'corrected', 'default')


def variant_files(variant='default'):
    """
    Parameter files of a configuration variant, in the order they apply.

    ``paper``: the printed values (``paper.yaml``); ``corrected``: plus the documented
    corrections (``corrections.yaml``, docs/paper_notes.md); ``default``: plus the tuned
    values (``tuned.yaml``, each traceable to its tuning report).
    """
    if variant not in VARIANTS:
        raise ValueError(f'variant must be one of {VARIANTS}, not {variant!r}')
    files = [resolve_config('paper')]
    if variant in ('corrected', 'default'):
        files.append(resolve_config('corrections'))
    if variant == 'default':
        files.append(resolve_config('tuned'))
    return files


def scenario_files(scenario, variant='default', extra=()):
    """
    Return the ordered parameter files for a scenario.

    The files of :func:`variant_files`, then the scenario's, then ``extra`` files.
    """
    files = variant_files(variant)
    files.append(resolve_config(f'scenario_{scenario}' if str(scenario).isdigit()
                                else scenario))
    files.extend(resolve_config(f) for f in extra)
    return files
