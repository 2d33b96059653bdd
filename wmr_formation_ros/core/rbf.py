"""
Radial basis function network of eqs. (16)-(17), and what it sees (``rbf.input``).

Output k of follower i is ``w_k^T xi_k(x_hat)`` with Gaussian basis
``xi_j(x) = exp(-sum_d (x_d - mu_jd)^2 / c_jd^2)``; both outputs share the basis.

``rbf.input`` chooses the network input (docs/paper_notes.md, item 15):

``paper``
    ``x_hat = (x, y, phi, v1_hat, v2_hat)`` as printed: the centre of node j is the
    scalar ``rbf.centers[j]`` repeated in all five coordinates, width
    ``rbf.widths[j]`` in all of them (Section 4.1).  The basis is active only near
    the diagonal of the absolute pose, so learning switches off as the team drives
    away from the origin.
``body_velocity``
    ``x_hat = (v1_hat, v2_hat)``: the uncertain terms of (14)-(19) -- back-EMF and
    Coriolis ``C_bar v``, friction (57), disturbance (58) -- expressed in the robot's
    body frame depend on the pseudo-velocity only, because ``J = Rot(phi) J_b`` with a
    constant ``J_b``.  The nodes form the grid ``rbf.linear_centers`` (m/s) x
    ``rbf.angular_centers`` (rad/s) with widths ``rbf.linear_width``,
    ``rbf.angular_width``; the proposed law rotates the network output into the world
    frame of ``z`` (and the adaptive law's error back into the body frame).  The basis
    is bounded and translation- and rotation-invariant.
"""

import numpy as np

from .kernel import INPUT_BODY, INPUT_PAPER

INPUTS = {'paper': INPUT_PAPER, 'body_velocity': INPUT_BODY}


class RBFBasis:
    """
    Gaussian basis with ``size`` nodes over a ``dimension``-dimensional input.

    Parameters
    ----------
    centers : array_like, (l,) or (l, D)
        Node centres; scalars are repeated in all ``D = 5`` coordinates (``paper``).
    widths : array_like, (l,) or (l, D) or scalar
        Node widths ``c_j`` (same units as the input), positive.
    mode : str
        ``'paper'`` or ``'body_velocity'`` (module docstring).

    """

    def __init__(self, centers, widths, mode='paper'):
        if mode not in INPUTS:
            raise ValueError(f"parameter 'rbf.input' must be one of {tuple(INPUTS)}, "
                             f'not {mode!r}')
        self.mode = mode
        self.code = INPUTS[mode]
        dim = 5 if mode == 'paper' else 2
        centers = np.asarray(centers, dtype=float)
        if centers.ndim == 1:
            centers = np.repeat(centers[:, None], dim, axis=1)
        if centers.ndim != 2 or centers.shape[1] != dim:
            raise ValueError("parameter 'rbf.centers' must give one centre per node")
        widths = np.asarray(widths, dtype=float)
        if widths.ndim <= 1:
            widths = np.broadcast_to(widths.reshape(-1, 1) if widths.ndim else widths,
                                     centers.shape)
        widths = np.broadcast_to(widths, centers.shape)
        if not np.all(np.isfinite(widths)) or np.any(widths <= 0.0):
            raise ValueError("parameter 'rbf.widths' must be positive")
        self.centers = np.ascontiguousarray(centers)
        self.inv_width_sq = np.ascontiguousarray(1.0 / widths ** 2)   # (l, D)
        self.size = centers.shape[0]
        self.dimension = dim

    @classmethod
    def from_params(cls, params, prefix='rbf.'):
        """Build from dotted parameters (``rbf.input`` and the keys of that input)."""
        mode = str(params.get(prefix + 'input', 'paper'))
        if mode == 'body_velocity':
            lin = np.asarray(params[prefix + 'linear_centers'], dtype=float).reshape(-1)
            ang = np.asarray(params[prefix + 'angular_centers'], dtype=float).reshape(-1)
            if lin.size == 0 or ang.size == 0:
                raise ValueError(f"parameters '{prefix}linear_centers' and "
                                 f"'{prefix}angular_centers' must not be empty")
            widths = np.array([float(params[prefix + 'linear_width']),
                               float(params[prefix + 'angular_width'])])
            if not np.all(widths > 0.0) or not np.all(np.isfinite(widths)):
                raise ValueError(f"parameters '{prefix}linear_width' and "
                                 f"'{prefix}angular_width' must be positive")
            grid = np.stack(np.meshgrid(lin, ang, indexing='ij'), axis=-1).reshape(-1, 2)
            return cls(grid, np.broadcast_to(widths, grid.shape), mode)
        return cls(params[prefix + 'centers'], params[prefix + 'widths'], mode)

    def inputs(self, p, v_hat):
        """Network input ``x_hat`` (N, D) from poses (N, 3) and velocity estimates (N, 2)."""
        if self.code == INPUT_PAPER:
            return np.concatenate([p, v_hat], axis=1)
        return np.array(v_hat, dtype=float)

    def __call__(self, x, inv_width_sq=None):
        """
        Basis vector ``xi(x)`` for inputs ``x`` (N, D) -> (N, l), eq. (17).

        ``inv_width_sq`` (N, l, D) gives every robot its own widths (batched gains).
        """
        diff = x[:, None, :] - self.centers[None, :, :]
        inv = self.inv_width_sq[None] if inv_width_sq is None else inv_width_sq
        return np.exp(-np.sum(diff * diff * inv, axis=2))
