"""The sweep's samples: seeded ±spread factors of the plant's P1 … P8, one spec per task.

Sample k draws from ``numpy.random.default_rng([seed, k])``, so a sample does not depend
on the number of samples or on the order in which tasks run.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from app.spec import ExperimentSpec, ReferenceSpec, RobotSpec
from rbc.exceptions import ParameterError
from robots.prosthesis.parameters import P_NAMES


@dataclass(frozen=True)
class SweepSpec:
    """One sample of the sweep.

    Attributes:
        seed: Base seed of the sweep.
        index: Sample number k (its RNG is ``default_rng([seed, k])``).
        spread: Half-width of the factors' range (0.3 for ±30 %).
        controller: Name of the leg's controller (robots.prosthesis.experiment.LEG_CONTROLLERS).
        duration: Trial length [s].
        iterations: Trials of a learning controller.
        strides: Strides of the default reference.
        base: The experiment every sample shares (reference, device, estimator, gains:
            the command's options); None: the designed gait of ``strides`` strides on the
            ideal device with Table 2's gains.
    """

    seed: int
    index: int
    spread: float
    controller: str
    duration: float | None
    iterations: int
    strides: int
    base: ExperimentSpec | None = None

    def experiment(self) -> ExperimentSpec:
        """The sample's spec: the base on the drawn plant under :attr:`controller`."""
        from robots.prosthesis.definition import LEG
        from robots.prosthesis.experiment import LEG_CONTROLLERS

        base = self.base or ExperimentSpec(
            RobotSpec(definition=LEG), ReferenceSpec(strides=self.strides)
        )
        learns = LEG_CONTROLLERS.entry(self.controller).learns
        return replace(
            base,
            robot=replace(
                base.robot, perturbation=dict(zip(P_NAMES, self.factors().tolist(), strict=True))
            ),
            reference=replace(base.reference, duration=self.duration),
            controller=replace(base.controller, name=self.controller),
            learning=replace(base.learning, iterations=self.iterations if learns else 1),
        )

    def factors(self) -> np.ndarray:
        """The eight multipliers of P1 … P8, shape (8,)."""
        rng = np.random.default_rng([self.seed, self.index])
        return rng.uniform(1.0 - self.spread, 1.0 + self.spread, len(P_NAMES))

    def plant_p(self) -> np.ndarray:
        """The drawn plant's P vector, shape (8,): the nominal P times :meth:`factors`."""
        from robots.prosthesis.plant import scaled_p

        return scaled_p(dict(zip(P_NAMES, self.factors(), strict=True)))


def specs(
    samples: int,
    seed: int,
    spread: float,
    controller: str,
    duration: float,
    iterations: int,
    strides: int = 4,
    base: ExperimentSpec | None = None,
) -> list[SweepSpec]:
    """The sweep's task inputs, one per sample (``base``: :attr:`SweepSpec.base`).

    Raises:
        ParameterError: ``samples`` < 1, ``seed`` < 0 or ``spread`` outside [0, 1).
    """
    if samples < 1:
        raise ParameterError(f"samples must be >= 1, got {samples}")
    if seed < 0:
        raise ParameterError(f"seed must be >= 0, got {seed}")
    if not 0.0 <= spread < 1.0:
        raise ParameterError(f"spread must be in [0, 1), got {spread}")
    return [
        SweepSpec(seed, k, spread, controller, duration, iterations, strides, base)
        for k in range(samples)
    ]
