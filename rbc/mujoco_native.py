"""The MuJoCo plant's passive forces as a compiled MuJoCo callback (no Python per stage).

MuJoCo calls its passive-force callback ``mjcb_passive`` at every evaluation of the
dynamics (each RK4 stage). A Python callback costs a few microseconds a call (40 calls per
1 ms interval at RK4 1e-4 s); :func:`passive_callback` is a Numba ``cfunc`` that MuJoCo's
bindings install as a native function pointer (``ctypes``), so a whole interval steps in
one ``mj_step(model, data, nstep)`` without re-entering Python. It adds, in MuJoCo's dof
space (shape (nv,)):

* the framework's smooth joint friction −f tanh(q̇) per dof
  (:meth:`rbc.model.RobotModel.joint_friction`);
* optionally the belt spring of :class:`rbc.contact.PlaneContact` at a MuJoCo site (the
  contact frame): depth d = height − z_site, F_Z = k d, F_X = β F_Z along the belt
  direction, τ += J_siteᵀ f with J_site from ``mj_jacSite`` (MuJoCo's own kinematics of the
  same URDF, equal to Pinocchio's to 1e-16).

Its parameters live in one block per process (:class:`PassiveBlock`: pointers into the
stepping ``MjData`` and the coefficients), whose address is compiled into the callback; the
plant that steps writes its own into it first (MuJoCo's callbacks are global: one plant
steps at a time in a process). The callback is compiled once per process, at first use
(about a second). :class:`Stepping` installs the callbacks around a plant's steps.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["SITE", "PassiveBlock", "Stepping", "passive_callback"]

#: Slots of the integer block: nv, then pointers to qvel, qfrc_passive, the friction
#: coefficients (nv,), site_xpos, the Jacobian buffer (3, nv); then the spring's site
#: (:data:`SITE`, −1: no spring).
_NV, _QVEL, _QFRC, _FRICTION, _XPOS, _JAC, SITE = range(7)

#: Slots of the float block: the plane's height [m], k [N/m], β, the belt direction (3,).
_HEIGHT, _K, _BETA, _DX, _DY, _DZ = range(6)


class PassiveBlock:
    """The parameters of :func:`passive_callback` for one MjData; :meth:`load` installs them.

    Args:
        data: The MjData that steps.
        friction: Smooth-friction coefficients f per MuJoCo dof, shape (nv,), float64.
        jacobian: A buffer of shape (3, nv), float64 (the site's Jacobian).
        spring: (height [m], k [N/m], β, belt direction (3,)) of the spring, or None; its
            site is ``ints[SITE]`` (set by the caller; −1: no spring).

    Attributes:
        ints: nv and the pointers (MuJoCo's arrays keep their place for the MjData's life;
            the arrays given here are kept alive by this object).
        floats: The spring's coefficients.
    """

    #: The process's block, whose address :func:`passive_callback` is compiled with.
    CURRENT_INTS = np.zeros(8, dtype=np.int64)
    CURRENT_FLOATS = np.zeros(8)

    def __init__(
        self,
        data: mujoco.MjData,
        friction: np.ndarray,
        jacobian: np.ndarray,
        spring: tuple[float, float, float, np.ndarray] | None = None,
    ) -> None:
        self.keep = (data, friction, jacobian)
        self.ints = np.zeros(8, dtype=np.int64)
        self.floats = np.zeros(8)
        self.ints[_NV] = data.qvel.size
        self.ints[_QVEL] = data.qvel.ctypes.data
        self.ints[_QFRC] = data.qfrc_passive.ctypes.data
        self.ints[_FRICTION] = friction.ctypes.data
        self.ints[_XPOS] = data.site_xpos.ctypes.data
        self.ints[_JAC] = jacobian.ctypes.data
        self.ints[SITE] = -1
        if spring is not None:
            height, k, beta, direction = spring
            self.floats[:6] = [height, k, beta, *direction]

    #: The block loaded last (its numbers are the callback's until another one loads).
    loaded: PassiveBlock | None = None

    def load(self) -> None:
        """Make this block the one the callback reads."""
        PassiveBlock.CURRENT_INTS[:] = self.ints
        PassiveBlock.CURRENT_FLOATS[:] = self.floats
        PassiveBlock.loaded = self


class Stepping:
    """MuJoCo's global callbacks around one plant's steps: a reusable context manager.

    On entry the plant's :class:`PassiveBlock` is loaded (unless it is already) and the
    compiled :func:`passive_callback` installed, the control callback given to
    :meth:`__call__` (None: none) too, and MuJoCo's profiling timer ``mjcb_time`` is off:
    the Python bindings point it at a clock, which MuJoCo reads about 30 times per RK4 step
    (timers only, no number of the simulation depends on them; a fifth of a step of the
    leg's MuJoCo plant). On exit the callbacks are cleared and the timer put back.

    Args:
        block: The plant's passive block, or None (no passive callback).
    """

    def __init__(self, block: PassiveBlock | None) -> None:
        self.block = block
        self.passive = passive_callback() if block is not None else None
        self.control = None
        self.timer = _timer()
        self.saved = None

    def __call__(self, control) -> Stepping:
        """Itself, with ``control`` (a MuJoCo control callback or None) for the next entry."""
        self.control = control
        return self

    def __enter__(self) -> Stepping:
        if self.block is not None and PassiveBlock.loaded is not self.block:
            self.block.load()
        mujoco.set_mjcb_control(self.control)
        mujoco.set_mjcb_passive(self.passive)
        self.saved, self.timer.value = self.timer.value, None
        return self

    def __exit__(self, *exc) -> None:
        mujoco.set_mjcb_control(None)
        mujoco.set_mjcb_passive(None)
        self.timer.value, self.control = self.saved, None


@functools.cache
def _timer() -> ctypes.c_void_p:
    """MuJoCo's global profiling-timer callback ``mjcb_time`` (a pointer, None: no timer)."""
    return ctypes.c_void_p.in_dll(_library(), "mjcb_time")


def _library() -> ctypes.CDLL:
    """MuJoCo's shared library of the installed bindings."""
    here = Path(mujoco.__file__).parent
    return ctypes.CDLL(str(sorted(here.glob("libmujoco.so*"))[0]))


@functools.cache
def passive_callback():
    """The compiled callback, a ``ctypes`` function pointer for ``mujoco.set_mjcb_passive``."""
    from numba import carray, cfunc, types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)

        return types.voidptr(address), codegen

    jac_site = _library().mj_jacSite
    jac_site.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
    jac_site.restype = None
    ints_at = PassiveBlock.CURRENT_INTS.ctypes.data
    floats_at = PassiveBlock.CURRENT_FLOATS.ctypes.data

    @cfunc(types.void(types.voidptr, types.voidptr), nopython=True)
    def passive(m, d):  # pragma: no cover - compiled; exercised through MuJoCo
        p = carray(pointer(ints_at), (8,), np.int64)
        c = carray(pointer(floats_at), (8,), np.float64)
        nv = p[_NV]
        qvel = carray(pointer(p[_QVEL]), (nv,), np.float64)
        qfrc = carray(pointer(p[_QFRC]), (nv,), np.float64)
        friction = carray(pointer(p[_FRICTION]), (nv,), np.float64)
        for i in range(nv):
            if friction[i] != 0.0:
                qfrc[i] -= friction[i] * np.tanh(qvel[i])
        site = p[SITE]
        if site < 0:
            return
        xpos = carray(pointer(p[_XPOS]), (3 * (site + 1),), np.float64)
        depth = c[_HEIGHT] - xpos[3 * site + 2]
        if depth <= 0.0:
            return
        jac_site(m, d, pointer(p[_JAC]), pointer(0), np.int32(site))
        jac = carray(pointer(p[_JAC]), (3 * nv,), np.float64)
        normal = c[_K] * depth
        tangential = c[_BETA] * normal
        fx, fy, fz = tangential * c[_DX], tangential * c[_DY], normal + tangential * c[_DZ]
        for i in range(nv):
            qfrc[i] += jac[i] * fx + jac[nv + i] * fy + jac[2 * nv + i] * fz

    return passive.ctypes
