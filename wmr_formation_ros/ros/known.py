"""
Every parameter a node of the package declares: unknown keys and wrong types in files.

A parameter file with a misspelt key (``proposd:`` instead of ``proposed:``) is valid
YAML and rcl accepts it, but nothing reads the key: the typo silently changes
nothing.  :func:`known_parameters` collects the names (and types) that the nodes
declare -- from their own declaration functions, so there is no second list -- plus
the keys only the tools read (:data:`TOOL_KEYS`).  The offline tools refuse a file
with an unknown key and name the closest known one (:func:`check_files`); each node
warns once about the parameters of its files that no node declares
(:func:`warn_undeclared`).
"""

import difflib
import functools
import math

from rclpy.parameter import Parameter

from ..core.config import load_parameter_files, resolve_config

T = Parameter.Type
# read by the offline simulator, the bringup and the lab-file check (core/lab.py), not by a node
TOOL_KEYS = {'scenario_duration': T.DOUBLE, 'scenario_name': T.STRING,
             'lab_file_version': T.INTEGER, 'arena.x': T.DOUBLE_ARRAY,
             'arena.y': T.DOUBLE_ARRAY}
# declared by rclpy itself
BUILTIN_KEYS = {'use_sim_time': T.BOOL, 'start_type_description_service': T.BOOL,
                'qos_overrides': None}
PER_ROBOT_PREFIXES = ('initial_poses.',)   # initial_poses.<robot>: one per robot


@functools.lru_cache(maxsize=1)
def known_parameters():
    """Return ``{name: Parameter.Type or None}`` of every parameter a node declares."""
    from .parameters import _infer_type, shipped_defaults
    from .specs import (follower_specs, guard_specs, LEADER_KEYS, leader_specs, simulator_specs,
                        team_guard_specs, visualizer_specs)
    known = dict(TOOL_KEYS)
    known.update(BUILTIN_KEYS)
    for specs in (follower_specs(), leader_specs(), simulator_specs(), visualizer_specs(),
                  team_guard_specs(), guard_specs()):
        for name, spec in specs.items():
            default = spec.default if spec.default is not None else shipped_defaults().get(name)
            known[name] = spec.ptype if spec.ptype is not None else (
                _infer_type(default) if default is not None else None)
    for keys in LEADER_KEYS.values():
        known.update({name: ptype for name, (ptype, _d, _t) in keys.items()})
    known['robots'] = T.STRING_ARRAY
    return known


def is_known(name):
    """Return whether some node (or tool) reads parameter ``name``."""
    if name in known_parameters() or name.startswith('qos_overrides.'):
        return True
    return any(name.startswith(p) and len(name) > len(p) for p in PER_ROBOT_PREFIXES)


def closest(name):
    """Return the known parameter name closest to ``name`` (difflib), or None."""
    candidates = list(known_parameters()) + [p + '<robot>' for p in PER_ROBOT_PREFIXES]
    match = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    return match[0] if match else None


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def _kind_error(value, ptype):
    """Reason why ``value`` does not fit ``ptype`` (None if it does or is unknown)."""
    if ptype is None:
        return None
    if ptype in (T.DOUBLE, T.INTEGER):
        ok = _number(value) and (ptype == T.DOUBLE or isinstance(value, int))
        return None if ok else f'must be a finite {"integer" if ptype == T.INTEGER else "number"}'
    if ptype in (T.DOUBLE_ARRAY, T.INTEGER_ARRAY):
        items = value if isinstance(value, list) else [value]
        return None if all(_number(v) for v in items) else 'must be a list of finite numbers'
    if ptype == T.BOOL:
        return None if isinstance(value, bool) else 'must be true or false'
    if ptype == T.STRING:
        return None if isinstance(value, str) else 'must be a string'
    if ptype == T.STRING_ARRAY:
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        return None if ok else 'must be a list of strings'
    return None


def value_error(name, value):
    """Reason why ``value`` is not usable for parameter ``name`` (type only), else None."""
    ptype = known_parameters().get(name)
    if ptype is None and any(name.startswith(p) for p in PER_ROBOT_PREFIXES):
        ptype = T.DOUBLE_ARRAY
    return _kind_error(value, ptype)


def check_files(paths, allow_unknown=False):
    """
    Check parameter files: readable, well-formed, known keys, values of the right kind.

    Returns the warnings (unknown keys when ``allow_unknown``); raises ``ValueError``
    with one line naming the file, the key and the reason otherwise.
    """
    warnings = []
    for path in paths:
        try:
            resolved = resolve_config(path)
        except FileNotFoundError as exc:
            raise ValueError(str(exc)) from None
        try:
            merged = load_parameter_files([resolved])
        except OSError as exc:
            raise ValueError(f'{resolved}: cannot read: {exc.strerror or exc}') from None
        except Exception as exc:   # noqa: B902 - yaml errors, malformed sections
            reason = ' '.join(str(exc).split())
            raise ValueError(f'{resolved}: not a ROS 2 parameter file: {reason}') from None
        for _node, section in merged.items():
            for name, value in section.items():
                if not is_known(name):
                    near = closest(name)
                    hint = f" (did you mean '{near}'?)" if near else ''
                    message = f"{resolved}: unknown parameter '{name}'{hint}"
                    if not allow_unknown:
                        raise ValueError(message)
                    warnings.append(message)
                    continue
                reason = value_error(name, value)
                if reason is not None:
                    raise ValueError(f"{resolved}: parameter '{name}' {reason}, "
                                     f'got {value!r}')
    return warnings


def warn_undeclared(node):
    """Log one warning listing the parameters of the node's files that no node declares."""
    declared = set(node._parameters)
    unknown = sorted(name for name in node._parameter_overrides
                     if name not in declared and not is_known(name))
    if unknown:
        hints = [f'{n} (did you mean {closest(n)}?)' if closest(n) else n for n in unknown]
        node.get_logger().warning(
            'parameters set in the parameter files but declared by no node of '
            f'wmr_formation_ros (ignored): {", ".join(hints)}')
    return unknown
