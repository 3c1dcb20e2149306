"""The plant integrator: stiff plants get an implicit method that is still exact enough."""

from __future__ import annotations

import numpy as np
import pytest

from rbc.exceptions import ChoiceError
from rbc.model import RobotModel
from rbc.simulation import STIFF_RATIO, RigidBodyPlant, choose_integrator, simulate
from rbc.trajectory import FourierTrajectory
from tests.utils import DAMPING, INERTIA, PUBLIC_URDF, STIFF_URDF, HeldEffort, leg


@pytest.fixture(scope="module")
def stiff(tmp_path_factory) -> RobotModel:
    path = tmp_path_factory.mktemp("stiff") / "stiff.urdf"
    path.write_text(STIFF_URDF)
    return RobotModel.from_urdf(path)


def test_stiff_plants_get_radau_and_others_rk45(stiff):
    """ρ h > STIFF_RATIO picks Radau (the hand, the stiff rotor); the leg and UR10 keep RK45."""
    hand = RobotModel.from_urdf(PUBLIC_URDF / "allegro_right_hand.urdf")
    for robot, expected in ((stiff, "Radau"), (hand, "Radau"), (leg(), "RK45")):
        x0 = np.concatenate([robot.check_pose(), np.zeros(robot.n)])
        choice = choose_integrator(RigidBodyPlant(robot), x0, 1e-3)
        assert choice.method == expected, choice
        assert (choice.rate * choice.step > STIFF_RATIO) == (expected == "Radau")
    rest = np.zeros(2)
    assert choose_integrator(RigidBodyPlant(stiff), rest, 1e-3, "BDF").method == "BDF"
    with pytest.raises(ChoiceError, match="'Radau'"):
        choose_integrator(RigidBodyPlant(stiff), rest, 1e-3, "Euler")


@pytest.mark.parametrize("control_period", [1e-3, None])
def test_radau_follows_the_exact_damped_rotor(stiff, control_period):
    """Held τ on I q̈ + b q̇ = τ: q(t) = τ/b (t − I/b (1 − e^{−b t / I})) to 1e-9 rad."""
    tau = 0.5
    reference = FourierTrajectory(1.0, np.zeros((1, 1)), ["spin"], 0.2)
    result = simulate(
        RigidBodyPlant(stiff),
        HeldEffort(tau),
        reference,
        np.zeros(2),
        0.2,
        control_period=control_period,
    )
    assert result.integrator == "Radau"
    t = result.t
    tc = INERTIA / DAMPING  # [s]
    exact = tau / DAMPING * (t - tc * (1.0 - np.exp(-t / tc)))
    np.testing.assert_allclose(result.q[:, 0], exact, atol=1e-9, rtol=0)
    np.testing.assert_allclose(result.v[1:, 0], tau / DAMPING, rtol=1e-4)
