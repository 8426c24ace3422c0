"""The plant: MuJoCo steps the robot; joint velocities saturate, eq. (7).

Velocity saturation is a saturated integrator: after every physics step each
joint velocity is clipped into ``[qdot_min_i, qdot_max_i]``.

Two substep loops, with the same bits:

* :meth:`Plant.run` is the reference, in Python: the controller is a MuJoCo
  control callback, installed for the first physics step of each control period
  only (it would hold its output on every other call anyway, and an installed
  Python callback costs about a microsecond per call, four calls per RK4 step).
  It is always uninstalled on exit, also on error, so no global survives a run.
* :meth:`Plant.run_compiled` is the same loop in C (``atls/sim/_cplant.c``): one
  call runs every period, and the controller is a Python callable with no
  argument, called before each period's first physics step.  It sees what the
  callback sees in that step's first forward pass (qpos, qvel and time are those
  before the step under every integrator: RK4, Euler, implicitfast), so the
  clock-sensor test of the callback is not needed there.  No MuJoCo callback is
  installed; a run refuses to start while a control callback is.

Where the model can produce no constraint row at any state (no possible contact,
no joint or tendon limit, no equality, no friction loss, no flex:
:func:`constraint_free`), both loops run with MuJoCo's constraint stage skipped
(``mjDSBL_CONSTRAINT``, set for the run and restored after it): the stage would
find nothing, the bits are the same (``tests/test_plant.py`` compares every
logged value), and an RK4 step of the paper's robot costs about 9 % less.
``Plant.skipped_stages`` says what was skipped (``summary.json``:
``plant_skipped``).

``IMPLEMENTATION`` says which loop a run uses by default: ``"C"`` when
``atls.sim._cplant`` imports, carries this module's ``LOOP_VERSION``, binds to the
``libmujoco`` the ``mujoco`` module has loaded (same ``mj_version()``) and steps
a test model to the same bits as ``mujoco.mj_step`` (checked once, on first use: the first
compiled run or the first read of ``IMPLEMENTATION``); otherwise a
:class:`PlantFallbackWarning` says why (``C_LOOP_PROBLEM``) and the Python loop
runs.  ``ATLS_PURE_PYTHON=1`` selects the Python loop without a warning.
"""

from __future__ import annotations

import contextlib
import glob
import os
from typing import Callable

import mujoco
import numpy as np

from atls.core import compiled
from atls.sim.robots import Robot

__all__ = ["Plant", "actuator_map", "constraint_free", "CLIP_TOL", "IMPLEMENTATION", "C_LOOP_PROBLEM", "LOOP_VERSION",
           "PlantFallbackWarning"]

CLIP_TOL = 1e-9
"""A clip counts as velocity saturation when it exceeds this fraction of the bound."""

LOOP_VERSION = 1
"""The version of the compiled loop's interface; ``atls/sim/_cplant.c`` carries the same number."""


class PlantFallbackWarning(compiled.FallbackWarning):
    """The compiled substep loop was expected but is not used; the (identical, slower) Python loop runs."""


_CHECK_XML = """<mujoco><option timestep="1e-3" integrator="RK4"/><worldbody><body>
<joint name="j" type="hinge" axis="0 1 0" damping="0.1"/><geom type="capsule" size=".02" fromto="0 0 0 .3 0 0"/>
</body></worldbody><actuator><motor joint="j"/></actuator></mujoco>"""


def _steps_like_mujoco(cplant) -> bool:
    """A pendulum stepped 30 times by the compiled loop and by ``mujoco.mj_step``: the same bits."""
    m = mujoco.MjModel.from_xml_string(_CHECK_XML)
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    for d in (a, b):
        d.qpos[0], d.ctrl[0] = 0.3, 0.2
    stepper = cplant.Stepper(m, a, a.qvel, [-0.5], [0.5], [0.0], True)
    clipped = np.zeros(3, dtype=np.int32)
    stepper.run(None, 3, 10, clipped)
    for _ in range(30):
        mujoco.mj_step(m, b)
        b.qvel[0] = min(max(b.qvel[0], -0.5), 0.5)
    return a.qpos.tobytes() == b.qpos.tobytes() and a.qvel.tobytes() == b.qvel.tobytes() and a.time == b.time


def _load_loop():
    """``(atls.sim._cplant or None, implementation name, problem)``: the compiled loop when it is usable."""
    _cplant, problem = compiled.load("sim._cplant", "LOOP_VERSION", LOOP_VERSION)
    if _cplant is None:
        return None, "Python", problem
    if not (hasattr(mujoco.MjModel, "_address") and hasattr(mujoco.MjData, "_address")):
        return None, "Python", "this mujoco gives no MjModel._address / MjData._address"
    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*")))
    why = [f"no libmujoco beside {mujoco.__file__}"]
    for lib in libs:
        try:
            _cplant.bind(lib, mujoco.mj_version())
            break
        except ImportError as e:
            why.append(str(e))
    else:
        return None, "Python", "atls.sim._cplant cannot bind to the loaded libmujoco (" + "; ".join(why[1:] or why) + ")"
    if not _steps_like_mujoco(_cplant):
        return None, "Python", "atls.sim._cplant steps a test model to other bits than mujoco.mj_step"
    return _cplant, "C", None


# IMPLEMENTATION, C_LOOP_PROBLEM (and _cplant): plain module attributes once the check has run, on the
# first call of _settled() or the first read of one of them (atls.core.compiled.settle)
_settled, __getattr__ = compiled.settled_on_first_use(
    globals(), ("_cplant", "IMPLEMENTATION", "C_LOOP_PROBLEM"), _load_loop,
    "the plant uses its Python substep loop", PlantFallbackWarning)


def actuator_map(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """For each actuator, the joint it drives and its gear; every joint needs exactly one motor."""
    joints = np.full(model.nu, -1, dtype=int)
    gears = np.ones(model.nu)
    for a in range(model.nu):
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ValueError(f"actuator {a} does not drive a joint")
        joints[a] = model.actuator_trnid[a, 0]
        gears[a] = model.actuator_gear[a, 0]
    if sorted(joints.tolist()) != list(range(model.njnt)):
        raise ValueError("the model needs exactly one motor per joint")
    return joints, gears


_D = mujoco.mjtDisableBit


def _may_collide(model: mujoco.MjModel) -> bool:
    """Whether two geoms of different bodies have matching contact bits, or an explicit pair exists
    (parent filtering and exclusions are ignored: a "may" that errs on the safe side)."""
    if model.npair > 0:
        return True
    ct, ca, body = model.geom_contype, model.geom_conaffinity, model.geom_bodyid
    match = ((ct[:, None] & ca[None, :]) | (ca[:, None] & ct[None, :])) != 0
    return bool(np.any(match & (body[:, None] != body[None, :])))


def constraint_free(model: mujoco.MjModel) -> bool:
    """Whether MuJoCo's constraint stage can produce no constraint row for ``model`` at any state.

    Rows come from contacts, joint and tendon limits, equalities, friction loss and flexes; a
    source counts unless its disable flag is set.  With none, ``qacc`` is the unconstrained
    ``qacc_smooth`` in every forward pass whether the stage runs or not."""
    flags = int(model.opt.disableflags)

    def on(bit) -> bool:
        return not flags & int(bit)

    if not on(_D.mjDSBL_CONSTRAINT):
        return True
    contact = on(_D.mjDSBL_CONTACT) and _may_collide(model)
    limit = on(_D.mjDSBL_LIMIT) and bool(np.any(model.jnt_limited) or np.any(model.tendon_limited))
    equality = on(_D.mjDSBL_EQUALITY) and model.neq > 0
    friction = on(_D.mjDSBL_FRICTIONLOSS) and bool(np.any(model.dof_frictionloss != 0)
                                                    or np.any(model.tendon_frictionloss != 0))
    return not (contact or limit or equality or friction or model.nflex > 0)


class Plant:
    """MuJoCo model and data of one robot, with velocity saturation (7).

    ``lean_stages`` (default on) skips MuJoCo's constraint stage during a run where
    :func:`constraint_free` proves it idle; ``skipped_stages`` names what a run skips."""

    def __init__(self, robot: Robot, saturate_velocity: bool = True, lean_stages: bool = True) -> None:
        self.model = robot.mj_model
        self.data = mujoco.MjData(self.model)
        self.qdot_min = robot.limits.qdot_min.tolist()
        self.qdot_max = robot.limits.qdot_max.tolist()
        self.saturate_velocity = saturate_velocity
        self.h = float(self.model.opt.timestep)
        self.actuator_joint, self.actuator_gear = actuator_map(self.model)
        self.clip_max = 0.0
        idle = lean_stages and (int(self.model.opt.disableflags) & int(_D.mjDSBL_CONSTRAINT)) == 0 \
            and constraint_free(self.model)
        self.skipped_stages: tuple[str, ...] = ("constraint",) if idle else ()

    @contextlib.contextmanager
    def pipeline(self):
        """A context in which the model steps as in a run: the idle stages skipped (the model's own
        flags restored on exit; the benchmarks time bare MuJoCo stepping in it too)."""
        opt = self.model.opt
        saved = opt.disableflags
        if self.skipped_stages:
            opt.disableflags = saved | int(_D.mjDSBL_CONSTRAINT)
        try:
            yield
        finally:
            opt.disableflags = saved

    def reset(self, q0: np.ndarray, qdot0: np.ndarray | None = None) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0 if qdot0 is None else qdot0
        mujoco.mj_forward(self.model, self.data)

    def _tolerances(self) -> list[float]:
        """Per joint, the clip that counts as saturation: ``CLIP_TOL`` of the larger bound."""
        return [CLIP_TOL * max(h, -lo) for h, lo in zip(self.qdot_max, self.qdot_min)]

    def run(self, callback, n_samples: int, substeps: int, clipped: np.ndarray) -> None:
        """``n_samples`` control periods of ``substeps`` physics steps each (the Python reference).

        ``callback`` is a MuJoCo control callback, installed for each period's first step.
        ``clipped[k]`` receives the number of steps of period k after which a
        joint velocity was saturated by more than ``CLIP_TOL`` (relative to its
        bound: a velocity riding its bound to rounding is clipped but not
        counted); ``clip_max`` the largest amount clipped.
        """
        with self.pipeline():
            self._substeps(callback, n_samples, substeps, clipped)

    def _substeps(self, callback, n_samples: int, substeps: int, clipped: np.ndarray) -> None:
        m, d = self.model, self.data
        qvel = d.qvel
        lo, hi = self.qdot_min, self.qdot_max
        joints = range(len(lo))
        step = mujoco.mj_step
        install = mujoco.set_mjcb_control
        saturate = self.saturate_velocity
        tol = self._tolerances()
        worst = 0.0
        try:
            for k in range(n_samples):
                install(callback)
                count = 0
                for s in range(substeps):
                    step(m, d)
                    if s == 0:
                        install(None)
                    if saturate:
                        hit = False
                        for j in joints:
                            v = qvel[j]
                            if v > hi[j]:
                                qvel[j] = hi[j]
                                over = v - hi[j]
                            elif v < lo[j]:
                                qvel[j] = lo[j]
                                over = lo[j] - v
                            else:
                                continue
                            if over > worst:
                                worst = over
                            if over > tol[j]:
                                hit = True
                        if hit:
                            count += 1
                clipped[k] = count
        finally:
            install(None)
            self.clip_max = worst

    def run_compiled(self, control: Callable[[], object] | None, n_samples: int, substeps: int,
                     clipped: np.ndarray) -> None:
        """As :meth:`run`, in C: ``control()`` (no argument; ``None``: no controller) is called before
        each period's first physics step, and must sample the controller at every call (the clock
        test of a callback does not apply: nothing is installed).  ``clipped`` is an int32 array.

        Raises RuntimeError where the compiled loop is not available, while a MuJoCo control callback
        is installed, and for an ``mju_error`` inside ``mj_step`` (with MuJoCo's message)."""
        _cplant, _, problem = _settled()
        if _cplant is None:
            raise RuntimeError(f"the compiled substep loop is not available: {problem or 'ATLS_PURE_PYTHON'}")
        if mujoco.get_mjcb_control() is not None:
            raise RuntimeError("a MuJoCo control callback is installed: the compiled loop runs without one")
        stepper = _cplant.Stepper(self.model, self.data, self.data.qvel, self.qdot_min, self.qdot_max,
                                  self._tolerances(), self.saturate_velocity)
        try:
            with self.pipeline():
                stepper.run(control, n_samples, substeps, clipped)
        finally:
            self.clip_max = stepper.worst
