"""The documents say what the code does: the QoS table, safety bounds, diagnostics states."""

from pathlib import Path
import re

import pytest

from wmr_formation_ros import contract
from wmr_formation_ros.diagnostics import Mode
from wmr_formation_ros.ros import validation as check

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
