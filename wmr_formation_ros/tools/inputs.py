"""
Bad input of the command line, one way: argument types, parameter-file checks, :class:`UsageError`.

The tools (``tune``, ``robustness``, ``identify``) and the command line raise
:class:`UsageError` for a wrong argument or an unusable parameter file; ``wmr-formation``
prints it as one line and exits with :data:`EXIT_USAGE` (:mod:`wmr_formation_ros.cli`).
"""

import argparse
import math
from pathlib import Path
import re
import sys

from ..core.config import config_dir, load_parameter_files, resolve_config, scenario_files

EXIT_USAGE = 2   # wrong arguments or an unusable parameter file (as argparse)


class UsageError(Exception):
    """A wrong argument or an unusable parameter file: one line, exit status 2."""


def positive_float(text):
    """Parse a finite number > 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'must be a positive number, not {text}')
    return value


def positive_int(text):
    """Parse an integer >= 1 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be at least 1, not {value}')
    return value


def int_list(text):
    """Check a comma-separated list of integers >= 1 (argparse type); return it as text."""
    values = [positive_int(part) for part in str(text).split(',') if part.strip()]
    if not values:
        raise argparse.ArgumentTypeError('needs at least one integer')
    return ','.join(str(v) for v in values)


def _file_setting(files, key):
    """Return the last of ``files`` that sets parameter ``key`` (the one that counts)."""
    found = None
    for path in files:
        try:
            merged = load_parameter_files([path])
        except Exception:  # noqa: B902 - reported by check_parameter_files
            continue
        if any(key in section for section in merged.values()):
            found = resolve_config(path)
    return found


def config_error(exc, files=()):
    """One-line message of a configuration error, naming the file that set the key."""
    message = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    match = re.search(r"parameter '([^']+)'", message)
    where = _file_setting(files, match.group(1)) if match else None
    return f'{where}: {message}' if where is not None else message


# shipped, but parameters of other packages' nodes (controller_manager): always checked
FOREIGN_FILES = frozenset({'ros2_control_example.yaml'})


def _shipped(path):
    """Whether ``path`` is one of the package's own parameter files (checked by the tests)."""
    try:
        path = Path(path).resolve()
        return path.parent == config_dir().resolve() and path.name not in FOREIGN_FILES
    except OSError:
        return False


def check_parameter_files(files, allow_unknown=False):
    """
    Refuse unreadable files, unknown keys and values of the wrong type (UsageError).

    The shipped files are skipped (``test_shipped_parameter_files_are_valid`` checks
    them): checking needs the nodes' declarations, i.e. importing rclpy (0.25 s of a
    1 s ``simulate``).
    """
    files = [f for f in files if not _shipped(f)]
    if not files:
        return
    from ..ros.known import check_files
    try:
        warnings = check_files(files, allow_unknown)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for warning in warnings:
        print(f'warning: {warning}', file=sys.stderr)


def scenario_parameter_files(scenario, variant, extra, allow_unknown=False, simulator=True,
                             duration=None):
    """
    Resolve and check the parameter files of a configuration; return them.

    A lab file among them (``lab_file_version``, docs/lab_file.md) is checked as a team
    on robots (:func:`.core.lab.check_lab`): ``simulator`` says whether initial poses
    are needed, ``duration`` (s) how long the leader's path must stay in the arena.
    """
    try:
        files = scenario_files(scenario, variant, extra)
    except (FileNotFoundError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    check_parameter_files(files, allow_unknown)
    check_lab_files(files, simulator, duration)
    return files


def check_lab_files(files, simulator=True, duration=None):
    """Refuse a lab file among ``files`` that misses a key or holds a wrong value (UsageError)."""
    from ..core.lab import check_lab, lab_files, LabFileError
    labs = lab_files(files)
    if not labs:
        return
    try:
        merged = load_parameter_files(files)
        for path in labs:
            check_lab(path, merged, simulator=simulator, duration=duration)
    except (LabFileError, ValueError, KeyError) as exc:
        raise UsageError(str(exc.args[0]) if exc.args else str(exc)) from None
