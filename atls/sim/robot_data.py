"""The installed example-robot-data package: where its URDFs are, and the short arm names.

``[robot] model = "example-robot-data:<alias>"`` names one of the arms of
:data:`ALIASES`; ``"example-robot-data:<path>"`` any URDF under the package's
``robots/`` folder (``ur_description/urdf/ur5_robot.urdf``).  Both are portable:
the folder is found from the installed distribution's file list, so a reference
means the same file in any virtual environment on any machine (a Ray worker's).
Mesh URIs ``package://example-robot-data/robots/...`` are relative to the
package's ``share`` folder (:func:`package_file`).

An alias may carry the interface limits of the real arm (:class:`InterfaceLimits`; the ``panda``
alias Franka's): the installed URDF of the alias carries them whatever reference names it
(:func:`alias_of`), and the generated ``models/panda.xml`` writes them as numerics.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

__all__ = ["PREFIX", "DISTRIBUTION", "InterfaceLimits", "FRANKA_SOURCE", "FRANKA_PANDA", "Alias", "ALIASES",
           "share_dir", "robots_dir", "share_relative", "package_file", "reference_problem", "is_urdf_reference",
           "resolve", "alias_of"]

PREFIX = "example-robot-data:"
"""Prefix of a model reference into the installed package."""

DISTRIBUTION = "example-robot-data"
_PACKAGE_URI = "package://"


@dataclass(frozen=True)
class InterfaceLimits:
    """The limits a real arm's controller enforces on each command, by joint name, and where they
    are published: what :class:`atls.core.dynamics.Limits`' optional fields get when the arm loads.

    ``qddot_max`` [rad/s^2], ``qdddot_max`` [rad/s^3] and ``tau_rate_max`` [N m/s] hold one
    symmetric limit per joint of ``joints``; ``tool_speed_max`` [m/s] bounds the tool frame's speed.
    """

    joints: tuple[str, ...]
    qddot_max: tuple[float, ...] | None = None
    qdddot_max: tuple[float, ...] | None = None
    tau_rate_max: tuple[float, ...] | None = None
    tool_speed_max: float | None = None
    source: str = ""

    PER_JOINT = ("qddot_max", "qdddot_max", "tau_rate_max")
    """The per-joint fields, by the names of :class:`atls.core.dynamics.Limits`."""

    def declared(self) -> dict[str, tuple[float, ...] | float]:
        """The limits declared, by field name (per-joint ones in the order of :attr:`joints`)."""
        keys = (*self.PER_JOINT, "tool_speed_max")
        return {k: v for k in keys if (v := getattr(self, k)) is not None}


FRANKA_SOURCE = "libfranka include/franka/rate_limiting.h"
"""Where Franka publishes the Panda's interface limits (``kMaxTorqueRate``, ``kMaxJointJerk``,
``kMaxJointAcceleration``, checked by libfranka every ``kDeltaT`` = 1e-3 s)."""

# The published numbers, not less libfranka's kLimitEps (1e-3): that margin is below 0.014 % of each
# limit, far inside the 1 % tolerance atls.experiment.metrics.INTERFACE_TOL judges a run with.
FRANKA_PANDA = InterfaceLimits(
    joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    qddot_max=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    qdddot_max=(7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    tau_rate_max=(1000.0,) * 7,
    source=FRANKA_SOURCE,
)
"""Franka's interface limits of the Panda (:data:`FRANKA_SOURCE`)."""


@dataclass(frozen=True)
class Alias:
    """A fixed-base arm of example-robot-data under a short name."""

    urdf: str
    """The URDF's path relative to the package's ``robots/`` folder."""
    fixed_joints: tuple[str, ...] = ()
    """Joints welded at position 0 (grippers, fingers): not part of the arm."""
    tool_frame: str = ""
    """The URDF link where the ``tool`` site (and Pinocchio frame) goes."""
    note: str = ""
    interface: InterfaceLimits | None = None
    """The real arm's interface limits (``None``: none declared)."""


ALIASES: dict[str, Alias] = {
    "ur3": Alias("ur_description/urdf/ur3_robot.urdf", (), "tool0",
                 "the description's effort limits (330/330/150/54/54/54 N m) are UR10's, not a real UR3's"),
    "ur5": Alias("ur_description/urdf/ur5_robot.urdf", (), "tool0"),
    "ur10": Alias("ur_description/urdf/ur10_robot.urdf", (), "tool0"),
    "panda": Alias("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2"),
                   "panda_hand_tcp", "finger_joint2 mimics finger_joint1: both welded", FRANKA_PANDA),
    "z1": Alias("z1_description/urdf/z1.urdf", ("jointGripper",), "gripperMover",
                "the SRDF's end effector is gripperMover (the welded jaw)"),
    "xarm7": Alias("xarm_description/urdf/xarm7.urdf", (), "link_eef"),
    "kinova": Alias("kinova_description/robots/kinova.urdf", (), "j2s6s200_end_effector",
                    "Jaco 2 j2s6s200; joints 1, 4 and 6 are continuous"),
    "so100": Alias("so_arm_description/urdf/so100.urdf", ("gripper",), "gripper",
                   "the joint 'gripper' (the jaw) is welded; the tool frame is the link 'gripper'"),
}
"""The short names of ``example-robot-data:<alias>``."""


@functools.lru_cache(maxsize=1)
def share_dir() -> Path:
    """The installed ``share`` folder that holds ``example-robot-data/robots``.

    Raises :class:`FileNotFoundError` when the package is not installed.
    """
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(f"the {DISTRIBUTION!r} package is not installed") from exc
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if DISTRIBUTION in parts and "share" in parts:
            i = parts.index("share")
            share = Path(dist.locate_file(Path(*parts[: i + 1])))
            if (share / DISTRIBUTION / "robots").is_dir():
                return share
    raise FileNotFoundError(f"no share/{DISTRIBUTION}/robots folder in the installed {DISTRIBUTION}")


def robots_dir() -> Path:
    """The installed ``.../share/example-robot-data/robots`` folder."""
    return share_dir() / DISTRIBUTION / "robots"


def share_relative(alias: str) -> str:
    """An alias's URDF relative to the share folder (``example-robot-data/robots/...``)."""
    return f"{DISTRIBUTION}/robots/{ALIASES[alias].urdf}"


def package_file(uri: str) -> Path | None:
    """The installed file of a ``package://example-robot-data/...`` URI, else ``None``."""
    if not uri.startswith(_PACKAGE_URI + DISTRIBUTION + "/"):
        return None
    return share_dir() / uri[len(_PACKAGE_URI):]


def reference_problem(ref: str) -> str | None:
    """What is wrong with the text of an ``example-robot-data:`` reference (``None``: nothing).

    Decided by the text alone: an alias, or a relative path of a ``.urdf`` file that
    stays inside ``robots/``.  Whether the file is installed is for :func:`resolve`.
    """
    rest = ref.removeprefix(PREFIX)
    if rest in ALIASES:
        return None
    p = PurePosixPath(rest)
    if not rest or p.is_absolute() or ".." in p.parts or "\\" in rest:
        return (f"{ref!r}: after {PREFIX!r} comes an alias ({', '.join(ALIASES)}) or the path of a URDF "
                "relative to the package's robots/ folder")
    if p.suffix.lower() != ".urdf":
        return f"{ref!r}: names neither an alias ({', '.join(ALIASES)}) nor a .urdf file"
    return None


def is_urdf_reference(ref: str) -> bool:
    """Whether a model reference names a URDF: ``example-robot-data:...`` or a ``.urdf`` file."""
    return ref.startswith(PREFIX) or ref.lower().endswith(".urdf")


def resolve(ref: str) -> tuple[Path, Alias | None]:
    """The installed URDF of an ``example-robot-data:`` reference, and its alias (if it is one).

    Raises :class:`ValueError` for a reference whose text is wrong and
    :class:`FileNotFoundError` for a file that is not installed.
    """
    problem = reference_problem(ref)
    if problem:
        raise ValueError(problem)
    rest = ref.removeprefix(PREFIX)
    alias = ALIASES.get(rest)
    path = robots_dir() / (alias.urdf if alias else rest)
    if not path.is_file():
        raise FileNotFoundError(f"{ref!r}: no file {path} in the installed {DISTRIBUTION}")
    return path, alias


def alias_of(path: str | Path) -> Alias | None:
    """The alias whose installed URDF is ``path`` (``None``: none is, or the package is not installed)."""
    try:
        target = Path(path).resolve()
        robots = robots_dir().resolve()
    except OSError:  # FileNotFoundError: not installed
        return None
    return next((a for a in ALIASES.values() if robots / a.urdf == target), None)
