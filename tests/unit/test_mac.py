"""MAC of a 3-DOF chain's mode shapes: identity against itself, a drop against a perturbed one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigh

from sysdiag.errors import InputDataError
from sysdiag.modal.mac import auto_mac, diagonal_drop, mac_matrix, shapes_from_lscf

IDENTITY_TOL = 1e-9


def chain_shapes(k=(1000.0, 1000.0, 1000.0), m=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Mass-normalised mode shapes of a grounded 3-mass spring chain."""
    k1, k2, k3 = k
    K = np.array([[k1 + k2, -k2, 0], [-k2, k2 + k3, -k3], [0, -k3, k3]])
    return eigh(K, np.diag(m))[1]


def test_chain_against_itself_is_the_identity():
    phi = chain_shapes()
    np.testing.assert_allclose(mac_matrix(phi, phi), np.eye(3), atol=IDENTITY_TOL)
    # any complex scale of a shape leaves the MAC at 1
    np.testing.assert_allclose(mac_matrix(phi, phi * [2.0, -1j, 0.3 + 0.1j]), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(auto_mac(phi), np.eye(3), atol=IDENTITY_TOL)


def test_perturbed_chain_shows_the_drop():
    phi = chain_shapes()
    psi = chain_shapes(k=(1000.0, 400.0, 1000.0))  # a weakened middle spring
    drop = diagonal_drop(phi, psi)
    assert np.all(drop > 1e-3)
    assert np.all(np.diag(mac_matrix(phi, psi)) < 1 - 1e-3)
    # a small perturbation drops less than a large one
    small = diagonal_drop(phi, chain_shapes(k=(1000.0, 900.0, 1000.0)))
    assert np.all(small < drop)


def test_shapes_from_lscf_and_mismatched_sets():
    selected = [{"mode_shape": [[1.0, 0.0], [0.5, 0.1]]}, {"mode_shape": [[0.0, 1.0], [1.0, 0.0]]}]
    phi = shapes_from_lscf(selected)
    assert phi.shape == (2, 2) and phi[1, 0] == 0.5 + 0.1j
    with pytest.raises(InputDataError, match="same degrees of freedom"):
        mac_matrix(np.ones((3, 2)), np.ones((2, 2)))
