"""
Carry a follower controller's state across a live parameter change or a gap.

A runtime ``set_parameters`` rebuilds the controller from the new parameter view
through :func:`wmr_formation_ros.core.controllers.build_controller` (which also
validates it) and then copies the state of the old instance, so a gain change
does not restart the adaptation.  What is kept:

* the same law and RBF size: NN weights, robust-term estimate, unwrapped heading,
  formation rates;
* unless the observer changed: the observer state.  A formation change does not
  rebuild the controller: it is applied smoothly
  (:mod:`wmr_formation_ros.core.formation_schedule`) and the observer follows it.

A change of the law (``controller``) or of the RBF network starts fresh.  The
copying itself is :meth:`FormationController.adopt_state` in the core.

After a gap in the data (fail-safe), :func:`reinitialize` restarts the observer
on the current measurement (pi_1 = z, pi_2 = 0) whatever
``observer.initialization`` says, so the estimate does not peak; the adaptive
estimates are kept.
"""

import numpy as np

from ..core.formation import output

OBSERVER_KEYS = ('observer.', 'proposed.delta', 'proposed.gamma_1',
                 'comparison.delta', 'comparison.gamma_1')


def transfer_state(old, new, changed):
    """Copy the state of controller ``old`` into ``new``; ``changed`` = changed names."""
    keep_observer = not any(name.startswith(OBSERVER_KEYS) for name in changed)
    return new.adopt_state(old, keep_observer)


def reinitialize(controller, pose, mask=None):
    """Restart observer and heading of ``mask`` (all) on the measured ``pose`` (N, 3)."""
    mask = np.ones(controller.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    controller.reset(mask, adaptation=False)
    pose = np.asarray(pose, dtype=float).reshape(controller.n, 3)
    controller.observer.reinitialize(output(pose, controller.rho, controller.theta), mask)
