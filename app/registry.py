"""The controller registry: every control law a command can run, by name, built from a setup.

One registry (:data:`CONTROLLERS`) holds each law's name, display label and constructor;
``app.track`` (any URDF robot), the leg's Table 3, robustness run and sweeps all build
their controllers through :func:`build_controller`. A constructor receives a
:class:`ControllerSetup`: the controller's model, the reference and trial length (the ILC
precomputes D_d from them), the :class:`~app.tuning.Tuning` (Q, R, SMC, α), the modelled
contact (T_e in u_add), the configuration q₀ of the fixed-point laws and, for the laws whose
gains no rule gives, :class:`ComparisonGains`.

Tuned values live with their robot (the leg's Table 2 tuning and tuned comparison gains:
:mod:`robots.prosthesis.gains`; any other robot: the rule of :mod:`app.tuning`). A
command offers the subset of names it has tuned values for (:meth:`Registry.subset`):
:data:`TRACK_CONTROLLERS` for ``app.track``; ``robots.prosthesis.experiment`` has the
leg's. Add a law here (an entry and a constructor) to make it available to every robot.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from app.trials import CONTROL_PERIOD
from app.tuning import Tuning
from controllers.adaptive_impedance import AdaptiveImpedance
from controllers.base import LearningLaw
from controllers.computed_torque import ComputedTorque, critically_damped
from controllers.ilc import IterativeLearning
from controllers.integral_sdre import IntegralSdre
from controllers.lqr import FixedLqr
from controllers.pd_gravity import PdGravity
from controllers.pd_sdre import PdSdre
from controllers.sdre import Sdre, check_gain_hold
from controllers.sliding_mode import SlidingMode
from rbc.contact import PlaneContact
from rbc.control import ControlLaw
from rbc.exceptions import ChoiceError, ParameterError
from rbc.model import RobotModel
from rbc.trajectory import Trajectory

#: Projection box of the adaptive law's estimate: θ₀ ± (50 % |θ₀| + floor), wider than
#: the ±30 % plant changes of the leg's robustness study.
ADAPTIVE_BOUND = 0.5


@dataclass(frozen=True)
class ComparisonGains:
    """Gains of the comparison laws that no rule gives (tuned per robot, then stored).

    Attributes:
        pd_bandwidth: PD + gravity ω per joint [rad/s]; K_p = m_ii ω², K_d = 2 m_ii ω.
        ct_bandwidth: Computed torque ω per joint [rad/s]; K_p = ω², K_d = 2ω.
        ai_bandwidth: Adaptive impedance ω per joint [rad/s]; λ = ω/2, B_t = 2 m_ii ω.
        ai_gamma: Adaptation rate γ (Γ = γ diag(max(|θ₀|, floor)²)).
        ai_phi: Boundary layer φ of the adaptive law's robust term [m/s or rad/s].
        ai_deadzone: Dead zone δ of its adaptation [m/s or rad/s] (None: δ = φ).
        integral_ratio: ρ of the integral weight Q_σ = ρ Q_pos [1/s²].
        integral_scale: κ of the integral SDRE's weight κ · blockdiag(ρ Q_pos, Q).
        lqr_scale: κ of the fixed-gain LQR's weight κ · Q.

    m_ii is the diagonal of M(q₀) at the setup's configuration.
    """

    pd_bandwidth: tuple[float, ...]
    ct_bandwidth: tuple[float, ...]
    ai_bandwidth: tuple[float, ...]
    ai_gamma: float
    ai_phi: float
    ai_deadzone: float | None
    integral_ratio: float
    integral_scale: float
    lqr_scale: float


@dataclass(frozen=True)
class ControllerSetup:
    """What a controller constructor receives.

    Attributes:
        robot: The controller's model (never a file).
        reference: The trajectory to track (the ILC precomputes D_d from it).
        duration: Trial length [s].
        tuning: Q, R, SMC Γ, K_d, Φ and the ILC rate α.
        contact: The modelled contact for T_e in u_add, or ``None``.
        q0: Configuration of the fixed-point laws (LQR linearisation, m_ii of M(q₀)),
            shape (n,) [m or rad]; ``None``: the reference's first sample.
        gains: The comparison laws' gains, or ``None`` (those laws then refuse to build).
        ilc_dt: Grid of the learned feedforward [s].
        learning_law: A learning law for the learning laws' slot instead of rule (27)
            (e.g. :class:`controllers.error_ilc.StrideLearning`), or ``None``.
        defer_gain: The SDRE-family laws (:class:`SdreFamily`: PD-SDRE and SDRE, with or
            without SMC and ILC) solve their gain after the command, for the next tick
            (:class:`controllers.sdre.RiccatiController`, ``defer_gain``): a real-time
            loop's setting. Other laws do not take it (:func:`check_gain_timing`).
        gain_hold: Ticks between the SDRE-family laws' solves (``gain_hold`` of
            :class:`controllers.sdre.RiccatiController`; 1: every tick).
    """

    robot: RobotModel
    reference: Trajectory
    duration: float
    tuning: Tuning
    contact: PlaneContact | None = None
    q0: np.ndarray | None = None
    gains: ComparisonGains | None = None
    ilc_dt: float = CONTROL_PERIOD
    learning_law: LearningLaw | None = None
    defer_gain: bool = False
    gain_hold: int = 1

    def __post_init__(self) -> None:
        check_gain_hold(self.gain_hold)

    def gain_timing(self) -> dict[str, object]:
        """The keywords of :attr:`defer_gain` and :attr:`gain_hold` that differ from the default."""
        timing: dict[str, object] = {}
        if self.defer_gain:
            timing["defer_gain"] = True
        if self.gain_hold != 1:
            timing["gain_hold"] = self.gain_hold
        return timing

    def configuration(self) -> np.ndarray:
        """q₀, shape (n,): :attr:`q0` or the reference's first sample."""
        if self.q0 is not None:
            return np.asarray(self.q0, dtype=float)
        return np.asarray(self.reference(0.0)[0], dtype=float)

    def diagonal_inertia(self) -> np.ndarray:
        """m_ii of M(q₀), shape (n,) [kg or kg m²]."""
        return np.diag(self.robot.mass_matrix(self.configuration())).copy()

    def comparison_gains(self, name: str) -> ComparisonGains:
        """:attr:`gains`, or a ParameterError naming the law ``name`` that needs them."""
        if self.gains is None:
            raise ParameterError(
                f"controller {name!r} needs tuned comparison gains (bandwidths, scales); "
                "give ControllerSetup(gains=...), e.g. robots.prosthesis.gains.GAINS"
            )
        return self.gains

    def sliding_mode(self) -> SlidingMode:
        """The SMC term of (20)–(22) with the tuning's Γ, K_d, Φ."""
        t = self.tuning
        return SlidingMode(self.robot.n, t.gamma, t.k_d, t.phi)

    def learning(self) -> LearningLaw:
        """:attr:`learning_law`, or the ILC of (23)–(27) on the reference with the tuning's α."""
        if self.learning_law is not None:
            return self.learning_law
        return IterativeLearning.from_reference(
            self.robot, self.reference, self.duration, self.ilc_dt, self.tuning.alpha
        )


Constructor = Callable[[ControllerSetup], ControlLaw]


@dataclass(frozen=True)
class SdreFamily:
    """Constructor of the SDRE / PD-SDRE laws with optional SMC and ILC terms.

    Attributes:
        law: :class:`~controllers.pd_sdre.PdSdre`, :class:`~controllers.sdre.Sdre` (or a
            subclass, e.g. the slow reference path ``SlowPdSdre``).
        sliding_mode: Add the SMC term of (20)–(22) with the tuning's Γ, K_d, Φ.
        learning: Add the ILC feedforward of (23)–(27) with the tuning's α.
        options: Further keyword arguments of the law (e.g. ``{"gain_hold": 5}``).
    """

    law: type
    sliding_mode: bool
    learning: bool
    options: Mapping[str, object] = field(default_factory=dict)

    def __call__(self, setup: ControllerSetup) -> ControlLaw:
        """The law on ``setup.robot`` with the tuning's Q, R and the modelled contact."""
        t = setup.tuning
        return self.law(
            setup.robot,
            np.asarray(t.Q),
            np.asarray(t.R),
            contact=setup.contact,
            sliding_mode=setup.sliding_mode() if self.sliding_mode else None,
            learning=setup.learning() if self.learning else None,
            **setup.gain_timing(),
            **self.options,
        )


def integral_sdre(setup: ControllerSetup) -> IntegralSdre:
    """Integral state control + SDRE + SMC: Q = κ blockdiag(ρ Q_pos, Q), the tuning's R."""
    g = setup.comparison_gains("integral-sdre-smc")
    n = setup.robot.n
    Q = g.integral_scale * np.asarray(setup.tuning.Q)
    return IntegralSdre(
        setup.robot,
        g.integral_ratio * Q[:n],
        Q,
        np.asarray(setup.tuning.R),
        contact=setup.contact,
        sliding_mode=setup.sliding_mode(),
    )


def adaptive_impedance(setup: ControllerSetup) -> AdaptiveImpedance:
    """Robust adaptive impedance control: λ = ω/2, B_t = 2 m_ii ω, k = the tuning's K_d."""
    g = setup.comparison_gains("adaptive-impedance")
    w = np.asarray(g.ai_bandwidth)
    return AdaptiveImpedance(
        setup.robot,
        bandwidth=0.5 * w,
        damping=2.0 * setup.diagonal_inertia() * w,
        k_robust=setup.tuning.k_d,
        phi=g.ai_phi,
        gamma=g.ai_gamma,
        deadzone=g.ai_deadzone,
        bound=ADAPTIVE_BOUND,
        contact=setup.contact,
    )


def pd_gravity(setup: ControllerSetup) -> PdGravity:
    """PD + gravity compensation: K_p = m_ii ω², K_d = 2 m_ii ω."""
    w = np.asarray(setup.comparison_gains("pd-gravity").pd_bandwidth)
    m = setup.diagonal_inertia()
    return PdGravity(setup.robot, m * w**2, 2.0 * m * w, contact=setup.contact)


def computed_torque(setup: ControllerSetup) -> ComputedTorque:
    """Computed torque (RNEA) + PD with a double pole at −ω per joint."""
    g = setup.comparison_gains("computed-torque")
    kp, kd = critically_damped(g.ct_bandwidth, setup.robot.n)
    return ComputedTorque(setup.robot, kp, kd, contact=setup.contact)


def fixed_lqr(setup: ControllerSetup) -> FixedLqr:
    """Fixed-gain LQR linearised at q₀: Q = κ · the tuning's Q, its R."""
    g = setup.comparison_gains("lqr")
    return FixedLqr(
        setup.robot,
        g.lqr_scale * np.asarray(setup.tuning.Q),
        np.asarray(setup.tuning.R),
        setup.configuration(),
        contact=setup.contact,
    )


@dataclass(frozen=True)
class ControllerEntry:
    """One controller of the registry.

    Attributes:
        name: Registry key (command-line name).
        label: Display name (the paper's Table 3 column title where it has one).
        learns: Learns across trials (ILC); the comparison runs the others once.
        build: Constructor: setup → control law.
    """

    name: str
    label: str
    learns: bool
    build: Constructor


class Registry(Mapping[str, ControllerEntry]):
    """Controller entries by name, in a fixed order; unknown names list the valid ones.

    Args:
        entries: The entries, in display order (names must be unique).
    """

    def __init__(self, entries: Iterable[ControllerEntry]) -> None:
        self._entries = {e.name: e for e in entries}

    def __getitem__(self, name: str) -> ControllerEntry:
        """The entry called ``name`` (KeyError if absent; see :meth:`entry`)."""
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        """The names, in order."""
        return iter(self._entries)

    def __len__(self) -> int:
        """Number of entries."""
        return len(self._entries)

    @property
    def names(self) -> tuple[str, ...]:
        """The names, in order."""
        return tuple(self._entries)

    def entry(self, name: str) -> ControllerEntry:
        """The entry called ``name``.

        Raises:
            ChoiceError: ``name`` is not in this registry (the message lists the names).
        """
        if name not in self._entries:
            raise ChoiceError("controller", name, self.names)
        return self._entries[name]

    def subset(self, names: Iterable[str]) -> Registry:
        """The entries called ``names``, in that order (ChoiceError on an unknown one)."""
        return Registry(self.entry(name) for name in names)


#: Every control law, by name.
CONTROLLERS = Registry(
    (
        ControllerEntry(
            "ilc-pd-sdre-smc", "ILC + PD-SDRE + SMC", True, SdreFamily(PdSdre, True, True)
        ),  # the final law (26) of the paper
        ControllerEntry(
            "pd-sdre-smc", "PD-SDRE + SMC", False, SdreFamily(PdSdre, True, False)
        ),  # robust PD-SDRE (22), no learning
        ControllerEntry("pd-sdre", "PD-SDRE", False, SdreFamily(PdSdre, False, False)),  # (19)
        ControllerEntry("sdre", "SDRE", False, SdreFamily(Sdre, False, False)),  # (9) + u_add
        ControllerEntry("ilc-sdre-smc", "ILC + SDRE + SMC", True, SdreFamily(Sdre, True, True)),
        ControllerEntry(
            "integral-sdre-smc", "Integral State Control + SDRE + SMC", False, integral_sdre
        ),  # Bavarsad et al. 2020
        ControllerEntry(
            "adaptive-impedance", "Robust Adaptive Impedance Control", False, adaptive_impedance
        ),  # Azimi et al. 2015
        ControllerEntry("pd-gravity", "PD + gravity compensation", False, pd_gravity),
        ControllerEntry("computed-torque", "Computed torque (RNEA) + PD", False, computed_torque),
        ControllerEntry("lqr", "Fixed-gain LQR (at x_initial)", False, fixed_lqr),
    )
)

#: The laws the tuning rule of :mod:`app.tuning` tunes completely: ``app.track``'s.
TRACK_CONTROLLERS = CONTROLLERS.subset(
    ("ilc-pd-sdre-smc", "pd-sdre-smc", "pd-sdre", "sdre", "ilc-sdre-smc")
)


def check_gain_timing(name: str, setup: ControllerSetup, registry: Registry = CONTROLLERS) -> None:
    """ParameterError if ``setup`` asks for a gain timing that the law ``name`` does not take.

    Only the :class:`SdreFamily` laws take ``defer_gain`` and ``gain_hold`` (from the setup,
    not also from their registry options).
    """
    timing = setup.gain_timing()
    if not timing:
        return
    build = registry.entry(name).build
    if not isinstance(build, SdreFamily):
        raise ParameterError(
            f"controller {name!r} has no SDRE gain to time ({', '.join(timing)}: for the "
            "PD-SDRE and SDRE laws only)"
        )
    both = sorted(set(timing) & set(build.options))
    if both:
        raise ParameterError(f"controller {name!r} sets {', '.join(both)} itself")


def build_controller(
    name: str, setup: ControllerSetup, registry: Registry = CONTROLLERS
) -> ControlLaw:
    """The controller called ``name`` in ``registry``, built from ``setup``.

    Args:
        name: Registry key.
        setup: What the constructor needs (model, reference, tuning, contact, ...).
        registry: :data:`CONTROLLERS` or a command's subset of it.

    Raises:
        ChoiceError: ``name`` is not in ``registry`` (the message lists its names).
        ParameterError: A comparison law without ``setup.gains``; a gain timing the law
            does not take (:func:`check_gain_timing`).
    """
    check_gain_timing(name, setup, registry)
    return registry.entry(name).build(setup)


def display_label(name: str, gains: ComparisonGains | None = None) -> str:
    """The row label of ``name`` as printed, saying when adaptation is off.

    The registry label, plus "(γ = 0: adaptation off)" when the adaptive law runs with
    ``gains.ai_gamma == 0`` (robust impedance control with the nominal model's
    feedforward Y θ₀).
    """
    e = CONTROLLERS.entry(name)
    if name == "adaptive-impedance" and gains is not None and gains.ai_gamma == 0.0:
        return f"{e.label} (γ = 0: adaptation off)"
    return e.label
