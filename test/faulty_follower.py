"""
A follower_controller process with an injected fault (issue #14 tests only).

``FAULT=raise``: the controller's step raises on call ``FAULT_AFTER``;
``FAULT=nan``: that step returns a non-finite command;
``FAULT=escape``: like ``raise``, with the node's callback guards removed, so the
exception reaches :func:`wmr_formation_ros.ros.runtime.run`.
Everything else is the installed node: ``python test/faulty_follower.py --ros-args ...``.
"""

import dataclasses
import os

import numpy as np

from wmr_formation_ros.nodes import follower_controller as node

MODE = os.environ['FAULT']
AFTER = int(os.environ.get('FAULT_AFTER', '10'))
_build = node.build


def faulty_build(view, rho, theta):
    """Build the controller as the node does, with a step that fails once."""
    controller, warnings = _build(view, rho, theta)
    step, calls = controller.step, [0]

    def faulty_step(*args):
        calls[0] += 1
        out = step(*args)
        if calls[0] == AFTER:
            if MODE == 'nan':
                return dataclasses.replace(out, u_commanded=np.full_like(out.u_commanded,
                                                                         np.nan))
            raise RuntimeError('injected fault')
        return out
    controller.step = faulty_step
    return controller, warnings


node.build = faulty_build
if MODE == 'escape':
    node.FollowerController._guarded = lambda self, callback, what, on_error=None: callback

if __name__ == '__main__':
    node.main()
