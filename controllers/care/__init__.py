"""The parts of the CARE solver of :mod:`controllers.riccati`, one concept a module.

* :mod:`controllers.care.lyapunov` — the Lyapunov solves in symmetric Kronecker form;
* :mod:`controllers.care.residual` — the residual, its scale and the tests on it;
* :mod:`controllers.care.newton` — the Newton–Kleinman iterations (one equation, a stack);
* :mod:`controllers.care.weights` — checked inputs and the weights' factors;
* :mod:`controllers.care.direct` — the direct methods of the cold chain.

The public API (``solve_care``, ``CareSolver``, …) is :mod:`controllers.riccati`'s.
"""
