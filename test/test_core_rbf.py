"""Tests of the Gaussian RBF basis (17)."""

import numpy as np
import pytest

from wmr_formation_ros.core.rbf import RBFBasis
from wmr_formation_ros.core.simulation import Scenario


def test_basis_values_by_hand():
    """``xi_j(x) = exp(-||x - mu_j||^2 / c_j^2)`` with a scalar centre repeated 5 times."""
    basis = RBFBasis([-1.0, 0.0, 2.0], [1.0, 2.0, 0.5])
    assert basis.size == 3
    x = np.array([[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 0.5, 0.0, 2.0]])
    xi = basis(x)
    assert xi.shape == (2, 3)
    # x = 0: ||0 - mu 1||^2 = 5 mu^2
    np.testing.assert_allclose(xi[0], [np.exp(-5.0), 1.0, np.exp(-20.0 / 0.25)], rtol=1e-14)
    # x = (1, -1, 0.5, 0, 2), mu = -1: diffs (2, 0, 1.5, 1, 3) -> 4 + 0 + 2.25 + 1 + 9 = 16.25
    # mu = 0: 1 + 1 + 0.25 + 0 + 4 = 6.25, width 2; mu = 2: 1 + 9 + 2.25 + 4 + 0 = 16.25
    np.testing.assert_allclose(xi[1], [np.exp(-16.25), np.exp(-6.25 / 4.0),
                                       np.exp(-16.25 / 0.25)], rtol=1e-14)


def test_vector_centres_and_scalar_width():
    """Centres may be full 5-vectors; a scalar width broadcasts to every node."""
    centres = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    basis = RBFBasis(centres, 2.0)
    x = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_allclose(basis(x), [[1.0, np.exp(-(1 + 4 + 9 + 16 + 16) / 4.0)]],
                               rtol=1e-14)


def test_paper_basis():
    """Section 4.1: 13 nodes at -6..6 with width 5; the node at 0 peaks at the origin."""
    params = Scenario.load(1, 'default').simulator_params()
    basis = RBFBasis(params['rbf.centers'], params['rbf.widths'])
    assert basis.size == 13
    xi = basis(np.zeros((1, 5)))[0]
    assert xi[6] == 1.0
    np.testing.assert_allclose(xi, np.exp(-5.0 * np.arange(-6.0, 7.0) ** 2 / 25.0), rtol=1e-14)
    assert np.all((xi > 0.0) & (xi <= 1.0))


def test_invalid_basis():
    """Non-positive widths and malformed centres are rejected."""
    with pytest.raises(ValueError):
        RBFBasis([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError):
        RBFBasis(np.zeros((2, 3)), 1.0)
