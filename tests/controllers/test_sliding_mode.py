"""Sliding-mode term (20)–(22) with its boundary layer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controllers.sliding_mode import SlidingMode
from rbc.exceptions import ParameterError

SMC = SlidingMode(3, gamma=[51, 27, 9], k_d=[50, 75, 40], phi=[2, 2, 2])
finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(st.lists(finite, min_size=3, max_size=3), st.lists(finite, min_size=3, max_size=3))
def test_term_is_bounded_by_k_d_and_opposes_the_surface(e, e_dot):
    """|u_SMC| ≤ K_d and u_SMC · s ≤ 0 for any error."""
    e, e_dot = np.array(e), np.array(e_dot)
    u = SMC.term(e, e_dot)
    s = SMC.surface(e, e_dot)
    assert np.all(np.abs(u) <= SMC.k_d + 1e-12)
    assert np.all(u * s <= 0)


def test_linear_inside_the_boundary_layer_and_saturated_outside():
    """Inside |s| < φ the term is −K_d s / φ; outside it is −K_d sgn(s)."""
    e = np.zeros(3)
    np.testing.assert_allclose(SMC.term(e, np.array([1.0, -0.5, 0.1])), [-25, 18.75, -2])
    np.testing.assert_allclose(SMC.term(e, np.array([5.0, -9.0, 3.0])), [-50, 75, -40])


def test_non_positive_gains_are_refused():
    """Γ, K_d and Φ must be strictly positive."""
    with pytest.raises(ParameterError, match="phi"):
        SlidingMode(3, 1.0, 1.0, [1.0, 0.0, 1.0])
