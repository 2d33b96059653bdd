"""
Radial basis function network of eqs. (16)-(17).

Output k of follower i is ``w_k^T xi_k(x_hat)`` with Gaussian basis
``xi_kj(x) = exp(-||x - mu_kj||^2 / c_kj^2)`` over the state ``x_hat = (x, y, phi,
v_1_hat, v_2_hat)``.  As in Section 4.1 the centre of node j is the scalar
``mu_j`` repeated in all five coordinates, and both outputs share the basis.
"""

import numpy as np


class RBFBasis:
    """Gaussian basis with ``l`` nodes; centres ``(l,)`` scalars or ``(l, 5)`` vectors."""

    def __init__(self, centers, widths):
        centers = np.asarray(centers, dtype=float)
        widths = np.broadcast_to(np.asarray(widths, dtype=float), centers.shape[:1])
        if centers.ndim == 1:
            centers = np.repeat(centers[:, None], 5, axis=1)
        if centers.ndim != 2 or centers.shape[1] != 5:
            raise ValueError("parameter 'rbf.centers' must give one centre per node")
        if np.any(widths <= 0.0):
            raise ValueError("parameter 'rbf.widths' must be positive")
        self.centers = centers
        self.inv_width_sq = 1.0 / widths ** 2
        self.size = centers.shape[0]

    def __call__(self, x):
        """Basis vector ``xi(x)`` for states ``x`` (N, 5) -> (N, l), eq. (17)."""
        diff = x[:, None, :] - self.centers[None, :, :]
        return np.exp(-np.einsum('nlk,nlk->nl', diff, diff) * self.inv_width_sq)
