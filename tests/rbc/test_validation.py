"""rbc.validation: every validator accepts its valid inputs and names the bad one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rbc.exceptions import ParameterError
from rbc.validation import nonnegative_per_joint, positive_fields, positive_per_joint, spd_matrix


@dataclass(frozen=True)
class _Settings:
    a: float = 1.0
    b: float = 2.0


@given(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(["a", "b"]))
def test_positive_fields_accepts_exactly_finite_positive_values(value, name):
    """positive_fields raises iff the value is not finite and > 0, naming field and value."""
    settings = _Settings(**{name: value})
    if np.isfinite(value) and value > 0.0:
        positive_fields(settings, ("a", "b"), "demo")
    else:
        with pytest.raises(ParameterError, match=f"demo {name} must be finite and > 0"):
            positive_fields(settings, ("a", "b"), "demo")


def test_per_joint_validators_broadcast_a_scalar_and_name_the_argument():
    """A scalar becomes n entries; a wrong length or sign raises naming the argument."""
    np.testing.assert_array_equal(positive_per_joint("k", 2.0, 3), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(nonnegative_per_joint("d", 0.0, 2), [0.0, 0.0])
    with pytest.raises(ParameterError, match="k"):
        positive_per_joint("k", [1.0, 0.0, 1.0], 3)
    with pytest.raises(ParameterError, match="d"):
        nonnegative_per_joint("d", [-1.0, 0.0], 2)


def test_spd_matrix_refuses_an_indefinite_matrix():
    """An SPD matrix passes unchanged; an indefinite one raises naming the argument."""
    np.testing.assert_array_equal(spd_matrix("Q", np.eye(2), 2), np.eye(2))
    with pytest.raises(ParameterError, match="Q"):
        spd_matrix("Q", np.diag([1.0, -1.0]), 2)
