"""URDF text: welding joints, reading the moving joints' limits and dynamics, finding mesh files.

Both simulators read the same text: :func:`weld` gives the URDF with the joints
that are not part of the arm (grippers, fingers) turned into ``fixed`` joints
at position 0, and :func:`as_revolute` writes ``continuous`` joints as unbounded
``revolute`` ones for Pinocchio (one coordinate each, ``nq = nv``, as MuJoCo has
them).  :func:`read_joints` gives each moving joint's ``<limit>`` and
``<dynamics>``; :func:`joint_limits` the effort and velocity bounds with a
user's overrides, refusing a joint that has none.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atls.sim import robot_data

__all__ = ["UrdfError", "UrdfJoints", "MOVING", "parse", "weld", "equal_limits", "as_revolute", "read_joints",
           "joint_limits", "override", "mesh_file"]

MOVING = ("revolute", "continuous", "prismatic")
"""The 1-DoF URDF joint types an atls robot may have (``fixed`` ones are welded)."""

_WELD_REMOVES = ("limit", "mimic", "axis", "dynamics", "safety_controller", "calibration")

Overrides = Mapping[str, float] | Sequence[float] | float | None
"""Per-joint values: a mapping joint name -> value, one value per moving joint, or one for all."""


class UrdfError(ValueError):
    """A URDF that cannot become an atls robot; ``key`` names the ``[robot]`` key to change
    (``model``, ``fixed_joints``, ``tool_frame``, ``effort``, ``velocity``)."""

    def __init__(self, key: str, message: str) -> None:
        self.key, self.message = key, message
        super().__init__(message)


def parse(path: str | Path) -> ET.Element:
    """The ``<robot>`` element of a URDF file."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UrdfError("model", f"{path}: not valid XML: {exc}") from None
    if root.tag != "robot":
        raise UrdfError("model", f"{path}: not a URDF (the root element is <{root.tag}>, not <robot>)")
    if root.find("link") is None:
        raise UrdfError("model", f"{path}: no <link> (an unexpanded xacro file?)")
    return root


def _joints(root: ET.Element) -> dict[str, ET.Element]:
    """The kinematic tree's joints by name (a ``<transmission>``'s ``<joint>`` is not a child of ``<robot>``)."""
    return {j.get("name"): j for j in root.findall("joint")}


def weld(path: str | Path, fixed_joints: Sequence[str] = ()) -> str:
    """The URDF text with ``fixed_joints`` welded (type ``fixed``: the child stays at the joint's
    origin, position 0).  Every other joint must be revolute, continuous, prismatic or fixed, and
    none may still mimic another (MuJoCo would couple it, Pinocchio not): all that are not are named
    in one :class:`UrdfError`.  A ``fixed`` joint's ``<mimic>`` couples nothing and is dropped; a
    moving joint's equal lower and upper bounds (which MuJoCo ignores, with a printed warning) are
    dropped too: the joint is unbounded in both simulators (:func:`equal_limits` names them)."""
    root = parse(path)
    joints = _joints(root)
    missing = [n for n in fixed_joints if n not in joints]
    if missing:
        raise UrdfError("fixed_joints", f"{path}: no joint {', '.join(map(repr, missing))}; "
                        f"its joints: {', '.join(joints)}")
    for name in fixed_joints:
        _strip(joints[name], _WELD_REMOVES)
        joints[name].set("type", "fixed")
    for j in joints.values():
        if j.get("type") == "fixed":
            _strip(j, ("mimic",))
    problems = _unsupported(joints)
    if problems:
        raise UrdfError("fixed_joints", f"{path}: joints atls cannot have as they are: "
                        f"{'; '.join(problems.values())}; only revolute, continuous, prismatic and fixed "
                        "joints that mimic none are supported: weld them ([robot] fixed_joints = "
                        f"[{', '.join(map(repr, [*fixed_joints, *problems]))}])")
    for name in equal_limits(root):
        lim = joints[name].find("limit")
        for k in ("lower", "upper"):
            lim.attrib.pop(k, None)
    return ET.tostring(root, encoding="unicode")


def _strip(j: ET.Element, tags: Sequence[str]) -> None:
    for tag in tags:
        for child in j.findall(tag):
            j.remove(child)


def _problem(j: ET.Element) -> str | None:
    """Why joint ``j`` cannot be an atls joint as it is (``None``: it can)."""
    kind = j.get("type")
    if kind not in MOVING + ("fixed",):
        return f"{j.get('name')!r} is {kind!r}"
    mimic = j.find("mimic")
    if mimic is not None:
        return f"{j.get('name')!r} mimics {mimic.get('joint')!r}"
    return None


def _unsupported(joints: Mapping[str, ET.Element]) -> dict[str, str]:
    """Every joint that cannot be an atls joint as it is, by name, with why."""
    problems = {name: _problem(j) for name, j in joints.items()}
    return {name: why for name, why in problems.items() if why}


def equal_limits(root: ET.Element) -> list[str]:
    """The revolute and prismatic joints of ``root`` whose ``<limit>`` gives equal ``lower`` and
    ``upper`` bounds (often ``0 0`` for "no bound"): MuJoCo ignores such a bound, so atls takes the
    joint as unbounded."""
    out = []
    for name, j in _joints(root).items():
        lim = j.find("limit")
        if j.get("type") not in ("revolute", "prismatic") or lim is None:
            continue
        lower, upper = lim.get("lower"), lim.get("upper")
        if lower is not None and upper is not None and float(lower) == float(upper):
            out.append(name)
    return out


def as_revolute(text: str) -> str:
    """``text`` with ``continuous`` joints written as ``revolute`` (for Pinocchio: one coordinate;
    the caller lifts their position bounds to +-inf)."""
    root = ET.fromstring(text)
    for j in root.findall("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
    return ET.tostring(root, encoding="unicode")


@dataclass(frozen=True)
class UrdfJoints:
    """The moving joints of a URDF text as it gives them, in its order."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    lower: np.ndarray
    """Position bounds; -inf / +inf for continuous joints and those whose ``<limit>`` gives none."""
    upper: np.ndarray
    effort: np.ndarray
    """NaN where missing."""
    velocity: np.ndarray
    """NaN where missing."""
    damping: np.ndarray
    """Viscous friction (``<dynamics damping>``)."""
    friction: np.ndarray
    """Coulomb friction (``<dynamics friction>``)."""

    def continuous(self) -> list[str]:
        return [n for n, k in zip(self.names, self.kinds) if k == "continuous"]

    def unbounded(self) -> list[str]:
        """The joints without position bounds: continuous ones, and those whose ``<limit>`` gives none."""
        return [n for n, lo, hi in zip(self.names, self.lower, self.upper) if np.isinf(lo) and np.isinf(hi)]


def _number(el: ET.Element | None, key: str, default: float = np.nan) -> float:
    v = el.get(key) if el is not None else None
    return float(v) if v is not None else default


def read_joints(text: str | ET.Element) -> UrdfJoints:
    """Limits and dynamics of the moving joints of a URDF text (or its parsed ``<robot>``)."""
    root = ET.fromstring(text) if isinstance(text, str) else text
    rows: list[tuple] = []
    for name, j in _joints(root).items():
        kind = j.get("type")
        if kind not in MOVING:
            continue
        lim, dyn = j.find("limit"), j.find("dynamics")
        # MuJoCo leaves a joint without lower and upper bounds unlimited (weld drops equal ones)
        bounded = kind != "continuous" and lim is not None and (lim.get("lower"), lim.get("upper")) != (None, None)
        rows.append((name, kind,
                     _number(lim, "lower", 0.0) if bounded else -np.inf,
                     _number(lim, "upper", 0.0) if bounded else np.inf,
                     _number(lim, "effort"), _number(lim, "velocity"),
                     _number(dyn, "damping", 0.0), _number(dyn, "friction", 0.0)))
    cols = list(zip(*rows)) if rows else [()] * 8
    return UrdfJoints(tuple(cols[0]), tuple(cols[1]), *(np.array(c, dtype=float) for c in cols[2:]))


def override(key: str, given: Overrides, names: Sequence[str], current: np.ndarray) -> np.ndarray:
    """``current`` with ``given`` (see :data:`Overrides`) in place; an unknown joint is a :class:`UrdfError`."""
    out = np.array(current, dtype=float)
    if given is None:
        return out
    if isinstance(given, Mapping):
        unknown = [k for k in given if k not in names]
        if unknown:
            raise UrdfError(key, f"no moving joint {', '.join(map(repr, unknown))}; the moving joints are "
                            f"{', '.join(names)}")
        for k, v in given.items():
            out[list(names).index(k)] = float(v)
        return out
    arr = np.atleast_1d(np.asarray(given, dtype=float))
    if arr.size == 1:
        return np.full(len(names), arr.item())
    if arr.size != len(names):
        raise UrdfError(key, f"has {arr.size} values for {len(names)} moving joints")
    return arr


def joint_limits(path: str | Path, joints: UrdfJoints, effort: Overrides = None,
                 velocity: Overrides = None) -> tuple[np.ndarray, np.ndarray]:
    """Effort and velocity bounds of the moving joints, the URDF's with ``effort`` / ``velocity``
    in place; a joint left without a positive finite value is a :class:`UrdfError` naming it."""
    eff = override("effort", effort, joints.names, joints.effort)
    vel = override("velocity", velocity, joints.names, joints.velocity)
    bad: dict[str, list[str]] = {"effort": [], "velocity": []}
    for key, values in (("effort", eff), ("velocity", vel)):
        for name, v in zip(joints.names, values):
            if not (np.isfinite(v) and v > 0):
                bad[key].append(f"{name} ({key} {'missing' if np.isnan(v) else v})")
    if bad["effort"] or bad["velocity"]:
        key = "effort" if bad["effort"] else "velocity"
        raise UrdfError(key, f"{path}: joints without a usable limit: {'; '.join(bad['effort'] + bad['velocity'])}; "
                        "give them in [robot] effort / velocity (a table joint name = value)")
    return eff, vel


def mesh_file(uri: str, urdf: str | Path) -> str:
    """A URDF mesh file name as a path: ``package://example-robot-data/...`` in the installed
    package, another ``package://<pkg>/...`` in a folder ``<pkg>`` above the URDF, a relative
    name beside the URDF.  Anything else is returned unchanged."""
    urdf = Path(urdf)
    if uri.startswith("package://"):
        installed = robot_data.package_file(uri)
        if installed is not None:
            return str(installed)
        pkg, _, rest = uri[len("package://"):].partition("/")
        for parent in urdf.parents:
            if parent.name == pkg:
                return str(parent / rest)
        return uri
    uri = uri.removeprefix("file://")
    p = Path(uri)
    return str(p if p.is_absolute() else urdf.parent / p)
