"""
Carry a follower controller's state across a live parameter change.

A runtime ``set_parameters`` rebuilds the controller from the new parameter view
through :func:`wmr_formation_ros.core.controllers.build_controller` (which also
validates it) and then copies the state of the old instance, so a gain change
does not restart the adaptation.  What is kept:

* the same law and RBF size: NN weights, robust-term estimate, unwrapped heading;
* unless the formation vector or the observer changed: the observer state (a new
  ``rho``/``theta`` changes the observed output, so the observer restarts from
  the next measurement, as at start-up).

A change of the law (``controller``) or of the RBF network starts fresh.  The
copying itself is :meth:`FormationController.adopt_state` in the core.
"""

OBSERVER_KEYS = ('formation.', 'observer.', 'proposed.delta', 'proposed.gamma_1',
                 'comparison.delta', 'comparison.gamma_1')


def transfer_state(old, new, changed):
    """Copy the state of controller ``old`` into ``new``; ``changed`` = changed names."""
    keep_observer = not any(name.startswith(OBSERVER_KEYS) for name in changed)
    return new.adopt_state(old, keep_observer)
