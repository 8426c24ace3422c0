"""Robots: one model, loaded by MuJoCo (the plant) and by Pinocchio (the KBE), checked to agree.

The model is an MJCF file (both libraries read the file) or a URDF file (MuJoCo's
model is built from it at load time by :mod:`atls.sim.urdf_robot`, Pinocchio reads
the same welded text).  Every model passes :func:`atls.sim.model_checks.check_torque_motors`
(one plain torque motor per joint) and :func:`atls.sim.model_checks.check_consistency`
(the two libraries' mass matrices and bias terms agree at random states; the
result is ``robot.consistency``).

The dynamics of eq. (5), ``tau = H(q) qddot + c(q, qdot) + F qdot + g(q)``, come
from Pinocchio's RNEA plus the viscous friction ``F`` read from the model's
joint damping (RNEA itself ignores damping).

A real arm's interface limits (``Limits.qddot_max``, ``qdddot_max``, ``tau_rate_max``,
``tool_speed_max``) come from the model where it declares them (an MJCF's numerics
:data:`INTERFACE_NUMERICS` and its text :data:`INTERFACE_SOURCE_TEXT`; the installed URDF of an
example-robot-data alias, :attr:`atls.sim.robot_data.Alias.interface`), each overridden by the
argument of :func:`load_robot` of its name.  The tool frame (``robot.tool``, a :class:`ToolFrame`)
is a URDF link, or a body or site of an MJCF model, by default the model's ``tool`` site.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from atls.core.dynamics import Limits
from atls.sim import robot_data, urdf_robot
from atls.sim.model_checks import (TOOL, TOOL_ATOL, Consistency, ModelMismatchError, check_consistency,
                                   check_torque_motors)
from atls.sim.urdf import Overrides

__all__ = ["Limits", "LimitsError", "Robot", "UrdfSource", "ToolFrame", "InverseDynamics", "load_robot",
           "VELOCITY_LIMIT_NUMERIC", "INTERFACE_NUMERICS", "INTERFACE_SOURCE_TEXT", "TOOL_FRAME_SITE", "CLOCK_SENSOR",
           "custom_text", "library_reason"]

VELOCITY_LIMIT_NUMERIC = "atls_velocity_limit"
"""Name of the MJCF ``<custom><numeric>`` holding the joint velocity bounds."""

INTERFACE_NUMERICS = {"qddot_max": "atls_acceleration_limit", "qdddot_max": "atls_jerk_limit",
                      "tau_rate_max": "atls_torque_rate_limit", "tool_speed_max": "atls_tool_speed_limit"}
"""Names of the MJCF ``<custom><numeric>`` holding the interface limits, by the field of
:class:`~atls.core.dynamics.Limits` they fill: one entry per joint, one for ``tool_speed_max``."""

INTERFACE_SOURCE_TEXT = "atls_interface_source"
"""MJCF ``<custom><text>`` naming where the interface limits come from (``Limits.interface_source``)."""

TOOL_FRAME_SITE = "atls_tool_frame"
"""The site added at the origin of an MJCF body named as the tool frame (MuJoCo's Jacobians are a site's)."""

CLOCK_SENSOR = "atls_clock"
"""Clock sensor added to the plant model; the control callback uses it to tell
the real state at the start of a step from the intermediate RK4 stages."""


class LimitsError(ValueError):
    """An argument of :func:`load_robot` (a limit, a URDF-only option) that does not fit the model;
    ``key`` names the argument."""

    def __init__(self, key: str, message: str) -> None:
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class UrdfSource:
    """How a robot was built from a URDF (what drawing it with its meshes needs again)."""

    path: Path
    fixed_joints: tuple[str, ...] = ()
    tool_frame: str | None = None


@dataclass(frozen=True)
class ToolFrame:
    """The robot's tool frame in both libraries: MuJoCo's site ``mj_site_id`` and Pinocchio's frame
    ``pin_frame_id`` are the same point (checked at load).

    ``name`` is what names it (a URDF link, an MJCF body or site); ``kind`` is ``"link"``, ``"body"``
    or ``"site"``.  Its linear velocity is ``J_v(q) qdot`` (:meth:`linear_jacobian`).
    """

    name: str
    kind: str
    mj_site_id: int
    pin_frame_id: int

    def linear_jacobian(self, model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """``J_v(q)`` (3 x n), the world-aligned linear part of the frame Jacobian of Pinocchio's
        ``model`` (or a copy of it: :class:`InverseDynamics`' has the same frames)."""
        return pin.computeFrameJacobian(model, data, q, self.pin_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]


@dataclass
class Robot:
    """A robot as both libraries see it, with its limits.

    ``mj_model`` is the plant (with the clock sensor added); ``pin_model`` is
    built from the same file (the same welded URDF text).  Joints are in the same
    order in both.
    """

    name: str
    model_path: Path
    mj_model: mujoco.MjModel
    pin_model: pin.Model
    friction: np.ndarray
    limits: Limits
    joint_names: tuple[str, ...]
    clock_adr: int
    extras: dict = field(default_factory=dict)
    consistency: Consistency | None = None
    """How far MuJoCo and Pinocchio differ at load (``consistency.rel`` the largest relative
    difference); ``None`` for a robot not loaded by :func:`load_robot`."""
    urdf: UrdfSource | None = None
    """The URDF a robot was built from at load time (``None`` for an MJCF model)."""
    notes: tuple[str, ...] = ()
    """What loading changed or dropped (Coulomb friction, continuous joints, ...)."""
    tool: ToolFrame | None = None
    """The tool frame (``None``: the model has no default one and none was named)."""

    @property
    def n(self) -> int:
        return len(self.joint_names)


class InverseDynamics:
    """Eq. (5) by Pinocchio: ``tau = rnea(q, v, a) + F v``; buffers allocated once.

    ``inertia_times(q, a)`` is ``H(q) a`` (one RNEA on a copy of the model with
    zero gravity, ``v = 0``), the ``b1`` of eq. (10) when ``a = Gamma'``.
    """

    def __init__(self, robot: Robot, mass_scale: float = 1.0, friction_scale: float = 1.0) -> None:
        # mass_scale / friction_scale model a controller whose model is off (the plant keeps the truth)
        self.model = robot.pin_model
        if mass_scale != 1.0:
            self.model = copy.deepcopy(robot.pin_model)
            for i in range(1, self.model.njoints):
                inertia = self.model.inertias[i]
                self.model.inertias[i] = pin.Inertia(inertia.mass * mass_scale, inertia.lever,
                                                     inertia.inertia * mass_scale)
        self.data = self.model.createData()
        self.model_h = copy.deepcopy(self.model)
        self.model_h.gravity = pin.Motion.Zero()
        self.data_h = self.model_h.createData()
        self.friction = robot.friction * friction_scale
        self._zero = np.zeros(robot.n)
        self._fv = np.zeros(robot.n)

    def tau(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``H(q) a + c(q, v) + F v + g(q)`` as a new array (the one RNEA returns)."""
        out = pin.rnea(self.model, self.data, q, v, a)
        np.multiply(self.friction, v, out=self._fv)
        out += self._fv
        return out

    def inertia_times(self, q: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``H(q) a`` as a new array."""
        return pin.rnea(self.model_h, self.data_h, q, self._zero, a)

    def rnea_models(self) -> tuple[pin.Model, pin.Data, pin.Model, pin.Data]:
        """``(model, data, model_h, data_h)``: what :meth:`tau` and :meth:`inertia_times` run RNEA on
        (:class:`atls.core.dynamics.RneaModels`), for the lean cycle's KBE evaluator."""
        return self.model, self.data, self.model_h, self.data_h

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return pin.crba(self.model, self.data, q).copy()

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``c(q, v) + g(q)`` (without friction)."""
        return pin.rnea(self.model, self.data, q, v, self._zero).copy()


def _joint_limits_from_mujoco(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint torque bounds: the intersection of what limits the joint's force,
    ``ctrlrange * gear`` and ``forcerange * gear`` of its motor (gain 1) and the
    joint's ``actuatorfrcrange``; NaN where nothing limits it."""
    n = m.njnt
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        j = m.actuator_trnid[a, 0]
        gear = m.actuator_gear[a, 0]
        gain = m.actuator_gainprm[a, 0] if m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED else 1.0
        if m.actuator_ctrllimited[a]:
            r = np.sort(m.actuator_ctrlrange[a] * gain * gear)
            lo[j], hi[j] = max(lo[j], r[0]), min(hi[j], r[1])
        if m.actuator_forcelimited[a]:
            r = np.sort(m.actuator_forcerange[a] * gear)
            lo[j], hi[j] = max(lo[j], r[0]), min(hi[j], r[1])
    for j in range(n):
        if m.jnt_actfrclimited[j]:
            lo[j], hi[j] = max(lo[j], m.jnt_actfrcrange[j, 0]), min(hi[j], m.jnt_actfrcrange[j, 1])
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    return lo, hi


def custom_text(m: mujoco.MjModel, name: str) -> str | None:
    """The MJCF ``<custom><text name=...>`` of a compiled model (``None``: there is none)."""
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    adr, size = m.text_adr[i], m.text_size[i]
    return bytes(m.text_data[adr : adr + size]).split(b"\0", 1)[0].decode()


def _numeric(m: mujoco.MjModel, name: str) -> np.ndarray | None:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    adr, size = m.numeric_adr[i], m.numeric_size[i]
    return np.array(m.numeric_data[adr : adr + size], dtype=float)


def _interface_from_mujoco(m: mujoco.MjModel, path: Path) -> tuple[dict[str, np.ndarray | float], str | None]:
    """The interface limits an MJCF model declares (:data:`INTERFACE_NUMERICS`) and their source
    (:data:`INTERFACE_SOURCE_TEXT`, else the file's name)."""
    out: dict[str, np.ndarray | float] = {}
    for key, name in INTERFACE_NUMERICS.items():
        data = _numeric(m, name)
        if data is None:
            continue
        size = 1 if key == "tool_speed_max" else m.njnt
        if data.size != size:
            raise LimitsError(key, f"the model's numeric {name!r} has {data.size} entries, it needs {size} "
                              f"(the model has {m.njnt} joints)")
        out[key] = float(data[0]) if key == "tool_speed_max" else data
    return out, (custom_text(m, INTERFACE_SOURCE_TEXT) or path.name) if out else None


def _interface_from_alias(declared: robot_data.InterfaceLimits | None,
                          names: Sequence[str]) -> dict[str, np.ndarray | float]:
    """An alias's interface limits in the model's joint order; a joint it names no limit for
    (one it does not know) is unlimited (inf)."""
    if declared is None or not set(declared.joints) & set(names):
        return {}
    out: dict[str, np.ndarray | float] = {}
    for key, values in declared.declared().items():
        if key == "tool_speed_max":
            out[key] = float(values)
        else:
            by_name = dict(zip(declared.joints, values))
            out[key] = np.array([by_name.get(n, np.inf) for n in names], dtype=float)
    return out


def _interface_limits(declared: dict[str, np.ndarray | float], source: str | None,
                      given: dict[str, float | Sequence[float] | None], n: int) -> dict:
    """The interface fields of :class:`Limits`: the model's, each replaced by the one given (a
    number: every joint; ``"none"``: dropped), checked (> 0; inf: that joint unlimited), and
    ``interface_source``."""
    out = dict(declared)
    named = [k for k, v in given.items() if v is not None]
    for key in named:
        v = given[key]
        if isinstance(v, str) and v == "none":  # dropped: no such limit, whatever the model declares
            out.pop(key, None)
        elif key == "tool_speed_max":
            out[key] = float(v)
        else:
            a = np.full(n, float(v)) if np.ndim(v) == 0 else np.asarray(v, dtype=float)
            if a.shape != (n,):
                raise LimitsError(key, f"has {a.size} entries, the model has {n} joints")
            out[key] = a
    for key, v in out.items():
        if key == "tool_speed_max":
            if not (math.isfinite(v) and v > 0):
                raise LimitsError(key, f"must be a finite number > 0, got {v}")
        elif np.any(np.isnan(v)) or np.any(v <= 0):
            raise LimitsError(key, f"must be > 0 for every joint, got {v.tolist()}")
    kept = [k for k in declared if k not in named]
    parts = ([source] if source and kept else []) + ([f"given: {', '.join(named)}"] if named else [])
    return {**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in out.items()},
            "interface_source": "; ".join(parts) or None}


def _velocity_limits_from_mujoco(m: mujoco.MjModel) -> np.ndarray:
    for i in range(m.nnumeric):
        if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_NUMERIC, i) == VELOCITY_LIMIT_NUMERIC:
            adr, size = m.numeric_adr[i], m.numeric_size[i]
            data = np.array(m.numeric_data[adr : adr + size], dtype=float)
            if size == m.njnt:
                return data
    return np.full(m.njnt, np.nan)


def _set_motor_ranges(spec: mujoco.MjSpec, names: Sequence[str], tau_min: np.ndarray, tau_max: np.ndarray) -> None:
    """Torque bounds given by the config become the motors' ranges too, so that the
    plant can apply every torque the controller may command (and no more).
    ``names`` are the joints in the compiled model's order (that of the bounds)."""
    names = list(names)
    for a in spec.actuators:
        if a.trntype != mujoco.mjtTrn.mjTRN_JOINT or a.target not in names:
            continue
        j = names.index(a.target)
        gear = float(a.gear[0]) or 1.0
        gain = float(a.gainprm[0]) if a.gaintype == mujoco.mjtGain.mjGAIN_FIXED else 1.0
        force = sorted([tau_min[j] / gear, tau_max[j] / gear])
        a.forcerange = force
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = sorted([force[0] / (gain or 1.0), force[1] / (gain or 1.0)])
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for joint in spec.joints:
        if joint.name in names and (joint.actfrclimited == mujoco.mjtLimited.mjLIMITED_TRUE
                                    or np.any(joint.actfrcrange)):
            j = names.index(joint.name)
            joint.actfrcrange = [tau_min[j], tau_max[j]]


def _add_clock(spec: mujoco.MjSpec) -> None:
    sensor = spec.add_sensor()
    sensor.type = mujoco.mjtSensor.mjSENS_CLOCK
    sensor.name = CLOCK_SENSOR


_ELEMENT = re.compile(r"^Element (?:name )?'([^']*)'(?:, id \d+)?(?:, line (\d+))?")
_FUSED = "The static bodies of the spec were fused before this error"


def library_reason(exc: BaseException) -> str:
    """One line of what MuJoCo (or Pinocchio) said when a model could not be loaded.

    MuJoCo's compile errors span lines: the reason (``Error: mass and inertia of moving bodies must
    be larger than mjMINVAL``), the element (``Element name 'l1', id 1, line 6``) and, for a spec,
    a notice that static bodies were fused.  The reason and the element are kept, the notice
    dropped; a text of another shape gives its last line.
    """
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.strip().startswith(_FUSED)]
    if not lines or not lines[0].startswith(("Error:", "XML Error:")):
        return lines[-1] if lines else type(exc).__name__
    reason = lines[0].removeprefix("Error:").strip()
    for line in lines[1:]:
        m = _ELEMENT.match(line)
        if m and m[1]:
            what = "body" if "bodies" in reason or "body" in reason else "element"
            reason += f" ({what} {m[1]!r}" + (f", line {m[2]}" if m[2] else "") + ")"
        elif m and m[2]:
            reason += f" (line {m[2]})"
    return reason


def _is_urdf(path: Path) -> bool:
    return path.suffix.lower() == ".urdf"


@dataclass
class _Source:
    """The uncompiled plant, the KBE model and what the source gives besides (before the checks)."""

    spec: mujoco.MjSpec
    pin_model: pin.Model
    velocity: dict[str, float] | None
    """Velocity bounds by joint name (URDF); ``None``: the MJCF's numeric."""
    notes: list[str]
    urdf: UrdfSource | None = None
    interface: robot_data.InterfaceLimits | None = None
    """The interface limits of a URDF's alias (:func:`atls.sim.robot_data.alias_of`); an MJCF's are numerics."""


def _mjcf_source(path: Path, urdf_args: dict) -> _Source:
    given = [k for k, v in urdf_args.items() if v is not None and (not hasattr(v, "__len__") or len(v) > 0)]
    if given:
        raise LimitsError(given[0], f"applies to URDF models only; {path.name} is an MJCF file")
    return _Source(mujoco.MjSpec.from_file(str(path)), pin.buildModelFromMJCF(str(path)), None, [])


def _mjcf_tool_site(spec: mujoco.MjSpec, path: Path, tool_frame: str | None) -> tuple[str, str, str, str] | None:
    """Where the tool frame of an MJCF spec is: ``(name, kind, MuJoCo site, Pinocchio frame)``.

    A named site is itself (Pinocchio's MJCF reader makes each site a frame of its name); a named
    body gets the site :data:`TOOL_FRAME_SITE` at its origin (Pinocchio: the body's frame); without
    a name, the model's ``tool`` site where it has one.  An unknown name is a :class:`LimitsError`
    on ``tool_frame``.
    """
    if tool_frame is None:
        return (TOOL, "site", TOOL, TOOL) if spec.site(TOOL) is not None else None
    if spec.site(tool_frame) is not None:
        return tool_frame, "site", tool_frame, tool_frame
    body = spec.body(tool_frame)
    if body is None or body == spec.worldbody:
        bodies = ", ".join(b.name for b in spec.bodies if b.name and b.name != "world")
        sites = ", ".join(x.name for x in spec.sites if x.name)
        raise LimitsError("tool_frame", f"{path.name} has no moving body or site {tool_frame!r}; its bodies: "
                          f"{bodies or 'none'}; its sites: {sites or 'none'}")
    body.add_site(name=TOOL_FRAME_SITE)
    return tool_frame, "body", TOOL_FRAME_SITE, tool_frame


def _tool_frame(m: mujoco.MjModel, pm: pin.Model, where: tuple[str, str, str, str] | None) -> ToolFrame | None:
    """The :class:`ToolFrame` of the compiled plant and Pinocchio's model, its site and frame checked
    to coincide (within :data:`~atls.sim.model_checks.TOOL_ATOL`) at a state off every axis."""
    if where is None:
        return None
    name, kind, site, frame = where
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    # a body is Pinocchio's BODY frame of its name, a site (MJCF reader) an OP_FRAME; a URDF's ``tool``
    # frame is the one added (an OP_FRAME) or the link itself where the link is named ``tool``
    ftype = {"body": pin.FrameType.BODY, "site": pin.FrameType.OP_FRAME}.get(kind)
    by = (frame,) if ftype is None else (frame, ftype)
    if sid < 0 or not pm.existFrame(*by):
        if kind == "site" and name == TOOL and sid >= 0:
            return None  # a default tool site Pinocchio's reader dropped: no default tool frame
        raise LimitsError("tool_frame", f"Pinocchio's model has no frame {frame!r} for the tool frame {name!r}")
    fid = pm.getFrameId(*by)
    d, pd = mujoco.MjData(m), pm.createData()
    # a fixed state away from zero (where symmetric placements could hide a wrong frame)
    q = np.clip(0.3 + 0.1 * np.arange(m.nq), pm.lowerPositionLimit, pm.upperPositionLimit)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    pin.framesForwardKinematics(pm, pd, q)
    gap = float(np.linalg.norm(d.site_xpos[sid] - pd.oMf[fid].translation))
    if gap > TOOL_ATOL:
        raise ModelMismatchError(f"the tool frame {name!r}: MuJoCo's site and Pinocchio's frame are {gap:.3g} m apart")
    return ToolFrame(name, kind, int(sid), int(fid))


def _urdf_source(path: Path, fixed_joints: Sequence[str], tool_frame: str | None, effort: Overrides,
                 velocity: Overrides) -> _Source:
    models = urdf_robot.build(path, fixed_joints=fixed_joints, tool_frame=tool_frame, effort=effort,
                              velocity=velocity)
    source = UrdfSource(path, tuple(fixed_joints), tool_frame or None)
    alias = robot_data.alias_of(path)
    return _Source(models.spec, models.pin_model, models.velocity, models.notes, source,
                   alias.interface if alias else None)


def _joint_names(m: mujoco.MjModel) -> tuple[str, ...]:
    return tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt))


def _limits(m: mujoco.MjModel, velocity: dict[str, float] | None, given: dict[str, Sequence[float] | None]) -> Limits:
    """The model's limits (motor ranges; the velocity numeric or the URDF's), overridden by ``given``;
    a missing lower bound is the negated upper one."""
    names = _joint_names(m)
    for key, v in given.items():  # before anything indexes them
        if v is not None and len(v) != len(names):
            raise LimitsError(key, f"has {len(v)} entries, the model has {len(names)} joints")
    lo, hi = _joint_limits_from_mujoco(m)
    vmax = np.array([velocity[n] for n in names]) if velocity is not None else _velocity_limits_from_mujoco(m)
    tau_max, tau_min, qdot_max, qdot_min = (given[k] for k in ("tau_max", "tau_min", "qdot_max", "qdot_min"))
    tmax = np.asarray(tau_max, dtype=float) if tau_max is not None else hi
    tmin = np.asarray(tau_min, dtype=float) if tau_min is not None else (lo if tau_max is None else -tmax)
    vmx = np.asarray(qdot_max, dtype=float) if qdot_max is not None else vmax
    vmn = np.asarray(qdot_min, dtype=float) if qdot_min is not None else -vmx
    return Limits(tmin.copy(), tmax.copy(), vmn.copy(), vmx.copy())


def load_robot(
    model_path: str | Path,
    *,
    tau_max: Sequence[float] | None = None,
    tau_min: Sequence[float] | None = None,
    qdot_max: Sequence[float] | None = None,
    qdot_min: Sequence[float] | None = None,
    timestep: float | None = None,
    integrator: str | None = None,
    fixed_joints: Sequence[str] = (),
    tool_frame: str | None = None,
    effort: Overrides = None,
    velocity: Overrides = None,
    qddot_max: float | Sequence[float] | None = None,
    qdddot_max: float | Sequence[float] | None = None,
    tau_rate_max: float | Sequence[float] | None = None,
    tool_speed_max: float | None = None,
) -> Robot:
    """Load an MJCF or URDF (``.urdf``) model into MuJoCo and Pinocchio, and check both.

    Limits come from the model (actuator ranges and the ``atls_velocity_limit``
    numeric; a URDF's ``<limit>``); any given ``tau_*`` / ``qdot_*`` overrides them
    and a missing lower bound is the negated upper one.  The caller checks
    ``robot.limits.problems()``.  The interface limits ``qddot_max``, ``qdddot_max``,
    ``tau_rate_max`` (a number for every joint, or one per joint) and ``tool_speed_max``
    [m/s] override the model's (see the module text); they are checked here.
    ``tool_frame`` names the tool frame (``robot.tool``): a URDF's link (of the ``tool``
    site and frame), an MJCF's body or site (default: its ``tool`` site); a
    ``tool_speed_max`` needs one.  URDF only: ``fixed_joints`` are welded at 0,
    ``effort`` / ``velocity`` replace the URDF's limits (a mapping joint name -> value).

    Raises :class:`LimitsError` or :class:`~atls.sim.urdf.UrdfError` (their ``key`` names
    the argument), :class:`~atls.sim.model_checks.ActuatorError` for actuators that are
    not plain torque motors, :class:`~atls.sim.model_checks.ModelMismatchError` where the
    libraries disagree, and the libraries' own errors for files they cannot read.
    """
    path = Path(model_path)
    if _is_urdf(path):
        source = _urdf_source(path, fixed_joints, tool_frame, effort, velocity)
    else:
        source = _mjcf_source(path, {"fixed_joints": fixed_joints, "effort": effort, "velocity": velocity})
    spec = source.spec
    tool_where = ((tool_frame, "link", TOOL, TOOL) if tool_frame else None) if _is_urdf(path) \
        else _mjcf_tool_site(spec, path, tool_frame)
    _add_clock(spec)
    if timestep is not None:
        spec.option.timestep = timestep
    if integrator is not None:
        spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    mj_model = spec.compile()
    pin_model = source.pin_model
    # Pinocchio's MJCF reader ignores <option gravity>; a URDF has none.
    pin_model.gravity = pin.Motion(np.asarray(mj_model.opt.gravity, dtype=float), np.zeros(3))
    names = _joint_names(mj_model)
    pin_names = tuple(pin_model.names[1:])
    if names != pin_names:
        raise ModelMismatchError(f"{path}: MuJoCo joints {names} and Pinocchio joints {pin_names} differ")
    if mj_model.nq != mj_model.nv or pin_model.nq != pin_model.nv:
        raise ModelMismatchError(f"{path}: only 1-DoF joints (hinge, slide) are supported")
    given = {"tau_max": tau_max, "tau_min": tau_min, "qdot_max": qdot_max, "qdot_min": qdot_min}
    limits = _limits(mj_model, source.velocity, given)
    declared, declared_source = ((_interface_from_alias(source.interface, names),
                                  source.interface.source if source.interface else None) if _is_urdf(path)
                                 else _interface_from_mujoco(mj_model, path))
    interface = _interface_limits(declared, declared_source, {"qddot_max": qddot_max, "qdddot_max": qdddot_max,
                                  "tau_rate_max": tau_rate_max, "tool_speed_max": tool_speed_max}, len(names))
    limits = replace(limits, **interface)
    if (tau_max is not None or tau_min is not None) and not limits.problems():
        _set_motor_ranges(spec, names, limits.tau_min, limits.tau_max)
        mj_model = spec.compile()
    check_torque_motors(mj_model)
    consistency = check_consistency(mj_model, pin_model, velocity=limits.qdot_max)
    tool = _tool_frame(mj_model, pin_model, tool_where)
    if limits.tool_speed_max is not None and tool is None:
        raise LimitsError("tool_frame", f"tool_speed_max bounds the tool frame's speed and {path.name} declares no "
                          "tool frame: name one (a body or site of an MJCF model, a link of a URDF)")
    clock = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, CLOCK_SENSOR)
    return Robot(
        name=spec.modelname or path.stem,
        model_path=path,
        mj_model=mj_model,
        pin_model=pin_model,
        friction=np.array(mj_model.dof_damping, dtype=float),
        limits=limits,
        joint_names=names,
        clock_adr=int(mj_model.sensor_adr[clock]),
        consistency=consistency,
        urdf=source.urdf,
        notes=tuple(source.notes),
        tool=tool,
    )
