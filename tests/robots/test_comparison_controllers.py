"""The leg's controllers of Table 3 (registry, tuned gains) and the perturbed plant of 4.2."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.cli import common as cli
from app.registry import CONTROLLERS, ControllerSetup, build_controller, display_label
from controllers.adaptive_impedance import (
    AdaptiveImpedance,
    nominal_parameters,
    slotine_li_regressor,
)
from controllers.base import ReferenceSample
from controllers.integral_sdre import IntegralSdre
from rbc.exceptions import ChoiceError, ParameterError
from rbc.simulation import RigidBodyPlant
from robots.prosthesis.experiment import LEG_CONTROLLERS, PAPER_TABLE3, run_controller
from robots.prosthesis.gains import GAINS, GAINS_SOURCE, TABLE2
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.plant import PerturbedLegPlant, scaled_p
from robots.prosthesis.reference import blended_reference
from tests.utils import assert_close, belt, leg, random_leg_states

#: RMSE bound per controller (RMSE1 [m], RMSE2 [rad], RMSE3 [rad]) on the 0.6 s run of
#: ``short_runs`` (blend + start of stance, 1 kHz, tuned gains, 2 trials of the ILC), at
#: about 2.5x the value measured when the bounds were set:
#:   ilc-pd-sdre-smc     2.13e-6, 2.77e-5, 1.04e-5
#:   pd-sdre-smc         7.32e-6, 9.28e-5, 3.43e-5
#:   integral-sdre-smc   8.95e-6, 1.78e-5, 5.37e-6
#:   adaptive-impedance  8.30e-8, 8.33e-7, 4.93e-6   (gamma = 0: adaptation off)
#:   pd-gravity          3.41e-6, 2.30e-5, 1.10e-4
#:   computed-torque     8.42e-8, 1.74e-7, 1.57e-6
#:   lqr                 6.89e-5, 1.50e-4, 3.39e-5
#: so a regression of one controller by more than ~2.5x fails its own test.
RMSE_BOUNDS = {
    "ilc-pd-sdre-smc": (5.5e-6, 7.0e-5, 2.6e-5),
    "pd-sdre-smc": (1.8e-5, 2.3e-4, 8.5e-5),
    "integral-sdre-smc": (2.2e-5, 4.5e-5, 1.4e-5),
    "adaptive-impedance": (2.1e-7, 2.1e-6, 1.2e-5),
    "pd-gravity": (8.5e-6, 5.8e-5, 2.7e-4),
    "computed-torque": (2.1e-7, 4.4e-7, 3.9e-6),
    "lqr": (1.7e-4, 3.7e-4, 8.5e-5),
}


@pytest.fixture(scope="module")
def short_runs():
    reference = blended_reference(strides=1)
    return {name: run_controller(name, reference, 0.6, 2).final.metrics for name in LEG_CONTROLLERS}


def test_every_controller_has_its_own_bound():
    """RMSE_BOUNDS and GAINS_SOURCE name exactly the leg's controllers (a new one needs both)."""
    assert set(RMSE_BOUNDS) == set(LEG_CONTROLLERS) == set(GAINS_SOURCE)


@pytest.mark.parametrize("name", LEG_CONTROLLERS.names)
def test_every_controller_tracks_the_nominal_leg(short_runs, name):
    """Each controller keeps every RMSE under its own bound and never saturates, 0.6 s run."""
    m = short_runs[name]
    assert np.all(np.array(m.rmse) < np.array(RMSE_BOUNDS[name])), (name, m.rmse)
    assert max(m.saturation_fraction) == 0.0


def test_adaptive_row_says_when_adaptation_is_off():
    """With gamma = 0 the adaptive row's printed label says so; the paper column is kept."""
    assert GAINS.ai_gamma > 0.0  # the tuned law adapts
    assert "adaptation off" not in display_label("adaptive-impedance", GAINS)
    off = dataclasses.replace(GAINS, ai_gamma=0.0)
    label = display_label("adaptive-impedance", off)
    assert "adaptation off" in label and "γ = 0" in label
    assert LEG_CONTROLLERS["adaptive-impedance"].label in PAPER_TABLE3  # the paper's column
    assert display_label("lqr", off) == LEG_CONTROLLERS["lqr"].label


def test_unknown_controller_lists_the_valid_ones():
    """An unknown controller name raises ChoiceError naming every registered controller."""
    with pytest.raises(ChoiceError) as info:
        LEG_CONTROLLERS.entry("pid")
    for name in LEG_CONTROLLERS:
        assert repr(name) in str(info.value)
    assert "'sdre'" not in str(info.value)  # a law the leg has no tuned values for
    names = LEG_CONTROLLERS.names
    with pytest.raises(ChoiceError):
        cli.parse_names("lqr, nope", "--controllers", names, "controller")
    assert cli.parse_names(" lqr, pd-gravity ,", "--controllers", names, "c") == [
        "lqr",
        "pd-gravity",
    ]
    with pytest.raises(ParameterError, match="--controllers is empty"):
        cli.parse_names(" , ", "--controllers", names, "controller")


def test_comparison_laws_need_tuned_gains():
    """Without comparison gains the laws that need them refuse to build, naming the law."""
    robot = leg()
    reference = blended_reference(strides=1)
    bare = ControllerSetup(robot, reference, 0.1, TABLE2)
    for name in ("integral-sdre-smc", "adaptive-impedance", "pd-gravity", "computed-torque", "lqr"):
        with pytest.raises(ParameterError, match=repr(name)):
            build_controller(name, bare)
    assert build_controller("pd-sdre", bare, CONTROLLERS).learning is None


def test_gain_timing_is_taken_by_the_sdre_laws_only():
    """defer_gain / gain_hold build into every SDRE-family law and are refused by the others."""
    robot = leg()
    reference = blended_reference(strides=1)
    timed = ControllerSetup(
        robot, reference, 0.1, TABLE2, gains=GAINS, defer_gain=True, gain_hold=2
    )
    for name in ("ilc-pd-sdre-smc", "pd-sdre-smc", "pd-sdre", "sdre", "ilc-sdre-smc"):
        law = build_controller(name, timed)
        assert (law.defer_gain, law.gain_hold) == (True, 2), name
    for name in ("integral-sdre-smc", "adaptive-impedance", "pd-gravity", "computed-torque", "lqr"):
        with pytest.raises(ParameterError, match=f"{name!r} has no SDRE gain to time"):
            build_controller(name, timed)
    for bad in (0, True, 1.5):
        with pytest.raises(ParameterError, match="gain_hold"):
            dataclasses.replace(timed, gain_hold=bad)


def test_unknown_parameter_lists_the_valid_ones():
    """A parameter name outside P1…P8 raises ChoiceError listing P1…P8."""
    with pytest.raises(ChoiceError) as info:
        scaled_p({"P9": 1.1})
    for name in P_NAMES:
        assert repr(name) in str(info.value)


def test_indefinite_mass_perturbation_is_refused():
    """P1 x 0.1 makes M_P indefinite: refused with a message giving the P values."""
    with pytest.raises(ParameterError) as info:
        PerturbedLegPlant.scaled({"P1": 0.1})
    message = str(info.value)
    assert "not positive definite" in message and "P1=5.146" in message
    PerturbedLegPlant.scaled({name: 0.7 for name in P_NAMES})  # ±30 % is accepted


def test_nominal_perturbed_plant_matches_the_urdf_plant():
    """With the nominal P, equation (2) and the URDF plant agree on q̈ and the GRF."""
    robot = leg()
    urdf_plant = RigidBodyPlant(robot, belt(robot))
    plant = PerturbedLegPlant(scaled_p({}))
    rng = np.random.default_rng(3)
    q_all, v_all = random_leg_states(rng, 20)
    for q, v in zip(q_all, v_all, strict=True):
        u = rng.normal(0.0, 100.0, 3)
        assert_close(plant.acceleration(q, v, u), urdf_plant.acceleration(q, v, u), 1e-9, "qdd")
        a, b = plant.contact_force(q), urdf_plant.contact_force(q)
        assert_close(a.force_world, b.force_world, 1e-9, "force")
        assert_close(a.generalized, b.generalized, 1e-9, "generalized")


def test_slotine_li_regressor_reproduces_the_model():
    """Y(q, q̇, q̇_r, q̈_r) θ₀ = M q̈_r + C(q, q̇) q̇_r + G + R(q̇) at random states."""
    robot = leg()
    theta = nominal_parameters(robot)
    rng = np.random.default_rng(5)
    q_all, v_all = random_leg_states(rng, 10)
    for q, v in zip(q_all, v_all, strict=True):
        v_r, a_r = rng.normal(size=3), rng.normal(size=3)
        expected = (
            robot.mass_matrix(q) @ a_r
            + robot.coriolis_matrix(q, v) @ v_r
            + robot.gravity(q)
            + robot.joint_friction(v)
        )
        assert_close(slotine_li_regressor(robot, q, v, v_r, a_r) @ theta, expected, 1e-10)


def test_adaptation_moves_the_estimate_and_respects_the_box():
    """Outside the dead zone θ̂ changes; it stays in θ₀ ± (bound |θ₀| + floor)."""
    robot = leg()
    ctrl = AdaptiveImpedance(robot, 20.0, 50.0, 10.0, 0.01, gamma=10.0, bound=0.2)
    ref = ReferenceSample(np.array([0.0, 1.2, 0.3]), np.zeros(3), np.zeros(3))
    q, v = np.array([0.02, 1.3, 0.2]), np.array([0.3, -1.0, 2.0])
    for k in range(200):
        ctrl.update(1e-3 * k, q, v, ref, ctrl.command(1e-3 * k, q, v, ref))
    assert np.any(ctrl.theta != ctrl.theta0)
    assert np.all(ctrl.theta >= ctrl.lower) and np.all(ctrl.theta <= ctrl.upper)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.theta, ctrl.theta0)


def test_integral_state_is_the_time_integral_of_the_error():
    """σ after 100 ticks of 1 ms at a constant error e is 0.1 s · e (rectangle rule)."""
    robot = leg()
    ctrl = IntegralSdre(robot, 1.0, np.ones(6), 1.0)
    ref = ReferenceSample(np.array([0.0, 1.2, 0.3]), np.zeros(3), np.zeros(3))
    e = np.array([0.01, -0.02, 0.03])
    for k in range(101):
        q = ref.r + e
        ctrl.update(1e-3 * k, q, np.zeros(3), ref, ctrl.command(1e-3 * k, q, np.zeros(3), ref))
    assert_close(ctrl.sigma, 0.1 * e, 1e-9, "sigma")


def test_adaptation_cuts_the_error_on_a_heavier_plant():
    """On the all-P +30 % plant the tuned adaptation (γ > 0) at least halves the hip RMSE."""
    reference = blended_reference(strides=1)
    rmse = {}
    for gamma in (0.0, GAINS.ai_gamma):
        gains = dataclasses.replace(GAINS, ai_gamma=gamma)
        heavy = {name: 1.3 for name in P_NAMES}
        run = run_controller(
            "adaptive-impedance", reference, 1.2, 1, perturbation=heavy, gains=gains
        )
        rmse[gamma] = np.array(run.final.metrics.rmse)
    adaptive, fixed = rmse[GAINS.ai_gamma], rmse[0.0]
    assert adaptive[0] < 0.5 * fixed[0], (adaptive, fixed)
    assert np.all(adaptive < fixed)
