"""Exceptions of the framework: one root error, one subclass per failure.

Every error carries the offending value and, where there is a finite set of
valid choices, lists them, so that a command-line entry point can print the
message on one line and exit without a traceback.
"""

from __future__ import annotations

from collections.abc import Iterable


class RbcError(Exception):
    """Root of every error raised by the framework."""


def _choices(values: Iterable[object]) -> str:
    return "[" + ", ".join(repr(v) for v in values) + "]"


class URDFNotFoundError(RbcError):
    """A URDF path that does not name a readable file."""

    def __init__(self, path: str) -> None:
        self.path = path
        super().__init__(f"URDF file not found: {path!r} (give the path of an existing .urdf file)")


class URDFParseError(RbcError):
    """A URDF file that is not well-formed XML or not a valid robot description."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: malformed URDF: {reason}")


class UnsupportedJointError(RbcError):
    """A URDF joint whose type the framework does not model."""

    VALID = ("revolute", "continuous", "prismatic", "fixed")

    def __init__(self, path: str, joint: str, joint_type: str) -> None:
        self.path = path
        self.joint = joint
        self.joint_type = joint_type
        super().__init__(
            f"{path}: joint {joint!r} has unsupported type {joint_type!r}; "
            f"valid joint types are {_choices(self.VALID)}"
        )


class FloatingBaseError(RbcError):
    """A robot with a floating base (a floating/planar joint, or legs hanging from its root)."""

    def __init__(self, path: str, reason: str, root_link: str) -> None:
        self.path = path
        self.reason = reason
        self.root_link = root_link
        super().__init__(
            f"{path}: {reason}, but the framework simulates fixed-base robots only; pass "
            f"--base fixed (RobotModel.from_urdf(..., base='fixed'), the default) to weld "
            f"{root_link!r} to the world"
        )


class NoMovingJointError(RbcError):
    """A robot description without any revolute, continuous or prismatic joint."""

    def __init__(self, path: str, robot: str, fixed: int) -> None:
        self.path = path
        super().__init__(
            f"{path}: robot {robot!r} has no moving joint ({fixed} fixed joint(s)): nothing to "
            "control; moving joints are of type ['revolute', 'continuous', 'prismatic']"
        )


class LockedJointError(RbcError):
    """A revolute or prismatic joint whose lower and upper limits leave it no motion."""

    def __init__(
        self,
        path: str,
        joint: str,
        lower: float,
        upper: float,
        bullet: bool = False,
        others: Iterable[str] = (),
    ) -> None:
        self.path = path
        self.joint = joint
        self.others = list(others)
        if lower == upper:
            what = f"lower = upper = {lower:g}"
            if lower == 0.0:
                what += " (the URDF default when <limit> has no lower/upper)"
        else:
            what = f"lower {lower:g} > upper {upper:g}"
        hint = (
            "; a description written for Bullet means an unlimited joint by lower > upper or "
            "no lower/upper: pass --joint-limits bullet (RobotModel.from_urdf(..., "
            "joint_limits='bullet'))"
            if bullet
            else ""
        )
        also = f" (and {_choices(self.others)}, the same)" if self.others else ""
        super().__init__(
            f"{path}: joint {joint!r}{also} has position limits {what}, so it cannot move; give "
            "its range in <limit lower=... upper=...>, or make it type='continuous' (unbounded) "
            f"or type='fixed'{hint}"
        )


class MasslessJointError(RbcError):
    """A moving joint that moves no inertia: M(q) is singular."""

    def __init__(
        self,
        path: str | None,
        joint: str,
        links: Iterable[str],
        reason: str = "have no <inertial>",
    ) -> None:
        self.path = path
        self.joint = joint
        self.links = list(links)
        shown = ", ".join(repr(x) for x in self.links[:4])
        more = f" and {len(self.links) - 4} more" if len(self.links) > 4 else ""
        super().__init__(
            f"{path or 'robot'}: joint {joint!r} moves no inertia (links {shown}{more} below "
            f"it {reason}), so the mass matrix M(q) is singular; give those links a mass, "
            "make the joint fixed, or add rotor inertia with --armature X "
            "(RobotModel.from_urdf(..., armature=X)) [kg m² or kg]"
        )


class SingularMotionError(MasslessJointError):
    """Moving joints that together move no inertia: M(q) is singular at a pose."""

    def __init__(
        self,
        path: str | None,
        weights: Iterable[tuple[str, float]],
        links: Iterable[str],
        smallest: float,
        largest: float,
        where: str,
    ) -> None:
        self.path = path
        self.weights = list(weights)
        self.joint = self.weights[0][0]
        self.links = list(links)
        motion = f"{self.weights[0][1]:.2f} {self.joint}" + "".join(
            f" {'+' if w >= 0 else '−'} {abs(w):.2f} {name}" for name, w in self.weights[1:]
        )
        shown = ", ".join(repr(x) for x in self.links[:4])
        more = f" and {len(self.links) - 4} more" if len(self.links) > 4 else ""
        why = (
            f"links {shown}{more} it turns are point masses (<inertia> 0)"
            if self.links
            else "no link it moves has inertia along it"
        )
        RbcError.__init__(
            self,
            f"{path or 'robot'}: the mass matrix M(q) is singular at {where} (smallest "
            f"eigenvalue {smallest:.1e} of {largest:.2g} [kg m² or kg]): the motion "
            f"{motion} moves no inertia ({why}); give those links a rotational <inertia>, or "
            "add rotor inertia with --armature X (RobotModel.from_urdf(..., armature=X)) "
            "[kg m² or kg]",
        )


class RobotDescriptionError(RbcError):
    """Several problems of one robot description, reported at once, each with its fix."""

    def __init__(self, path: str, problems: Iterable[RbcError]) -> None:
        self.path = path
        self.problems = list(problems)
        parts = [str(p).removeprefix(f"{path}: ") for p in self.problems]
        listed = " | ".join(f"({k}) {text}" for k, text in enumerate(parts, start=1))
        super().__init__(f"{path}: {len(parts)} problems: {listed}")


class MissingPackageError(RbcError):
    """An optional package a feature needs is not installed."""

    def __init__(self, package: str, extra: str, what: str) -> None:
        self.package = package
        self.extra = extra
        super().__init__(
            f"{what} need(s) the {package!r} package, which is not installed; install "
            f'the {extra!r} extra: pip install "rbc-prosthesis[{extra}]" (or pip install '
            f"{package})"
        )


class FrameNotFoundError(RbcError):
    """A frame name that is not a frame of the robot model."""

    def __init__(self, name: str, frames: Iterable[str]) -> None:
        self.name = name
        self.frames = list(frames)
        super().__init__(
            f"{name!r} is not a frame of the robot; valid frames are {_choices(self.frames)}"
        )


class JointNotFoundError(RbcError):
    """A joint name that is not a moving joint of the robot model."""

    def __init__(self, name: str, joints: Iterable[str]) -> None:
        self.name = name
        self.joints = list(joints)
        super().__init__(
            f"{name!r} is not a joint of the robot; valid joints are {_choices(self.joints)}"
        )


class StateShapeError(RbcError):
    """A state, velocity, command or gain vector of the wrong length."""

    def __init__(self, what: str, expected: int | tuple[int, ...], got: tuple[int, ...]) -> None:
        self.what = what
        self.expected = expected
        self.got = got
        super().__init__(f"{what} has shape {got}, expected {expected}")


class NonFiniteError(RbcError):
    """A NaN or Inf in a signal: where it was found and in which signal."""

    def __init__(self, signal: str, where: str) -> None:
        self.signal = signal
        self.where = where
        super().__init__(f"non-finite value (NaN or Inf) in {signal} at {where}")


class TrajectoryError(RbcError):
    """A reference trajectory that cannot be used (bad CSV, column, row or timing)."""


class InfeasibleReferenceError(RbcError):
    """No reference within the robot's position and effort limits could be built."""


class DivergenceError(RbcError):
    """A simulation whose state left the joint limits by more than the allowed margin."""


class OutputError(RbcError):
    """An output path that cannot be written (not a folder, no permission, ...)."""


class RiccatiError(RbcError):
    """A continuous-time algebraic Riccati equation that no method could solve."""


class ParameterError(RbcError):
    """An unknown parameter name or a parameter value outside its valid range."""

    def __init__(self, message: str) -> None:
        super().__init__(message)


class ChoiceError(RbcError):
    """A name that is not one of a finite set of valid choices."""

    def __init__(self, what: str, name: str, choices: Iterable[str]) -> None:
        self.what = what
        self.name = name
        self.choices = list(choices)
        super().__init__(f"unknown {what} {name!r}; valid choices are {_choices(self.choices)}")


class ViewerError(RbcError):
    """Root of the viewer's errors: the scene or its server could not be made."""


class PortInUseError(ViewerError):
    """A requested Meshcat port on which another process is already listening."""

    def __init__(self, host: str, port: int) -> None:
        self.host = host
        self.port = port
        super().__init__(
            f"port {port} on {host} is already in use; pass another port, "
            "or port=None to pick a free one"
        )


class MeshNotFoundError(ViewerError):
    """A visual mesh of a URDF that is not a file in any of the searched places."""

    def __init__(self, urdf: str, filename: str, searched: Iterable[str]) -> None:
        self.urdf = urdf
        self.filename = filename
        self.searched = list(searched)
        super().__init__(
            f"{urdf}: mesh {filename!r} could not be found (looked in "
            f"{self.searched}); pass package_dirs=[...] that contain it"
        )


class ServerStartError(ViewerError):
    """The local Meshcat server process exited or did not answer in time."""


class DeviceError(RbcError):
    """Root of the real-time device errors: a device that cannot be started or reached."""


class DeviceStartError(DeviceError):
    """A device process that exited or did not say hello in time; carries its last words."""


class DeviceLostError(DeviceError):
    """A device that stopped answering for good: its process died or its socket closed."""


class LogWriterError(DeviceError):
    """The flight log's writer process failed (could not start, write or close the file)."""
