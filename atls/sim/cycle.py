"""The lean control cycle: the reference cycle of :mod:`atls.sim.control` with its arithmetic in C.

At each sampling instant it does what :class:`atls.sim.control.ControlCallback` does,
with the same bits in every logged value: the measurement (noise, dropout hold),
the scaler, the joint reference (1), (3), (4), the computed torque (8) (written as
(9) when the scaler hands its KBE's terms), the saturation (6), ``data.ctrl`` and
the log row.  What changes is where the arithmetic runs: the numpy glue (about
45 small array operations and temporaries, two ``tolist`` and two Python loops
over the joints per sample) is one C kernel (``atls/sim/_ccycle.c``), called three
times per sample; Python keeps the scaler, the path ``Gamma(x)``, Pinocchio's
RNEA, the time-law and the filter step (itself in C, :mod:`atls.core.filter`).

* The measurement goes into two arrays registered with the kernel; they are the
  ``q``, ``qdot`` the scaler gets.
* A scaler that declares its KBE (``kbe``, :class:`atls.core.scaler.Scaler`), one the kernel
  computes (the reference evaluator, the constraints ``KERNEL_CONSTRAINTS``, a Pinocchio model),
  runs for the run with the same KBE built with the kernel's evaluator
  (:meth:`atls.core.bounds.KBE.using`; its own is put back after): per evaluation the path,
  the two RNEA calls of (10)-(11) and one kernel call for ``b2`` (11) and the bounds
  (12)-(15).  The KBE and the controller share their terms: ``Gamma`` is ``q_d``,
  ``Gamma' xdot`` is ``qdot_d`` and RNEA's velocity, ``Gamma'' xdot^2`` RNEA's
  acceleration and the first term of ``qddot_d``, and ``b1``, ``b2`` give the torque
  (9), the paper's point that the KBE reuses the controller's terms.
* A scaler with no terms (``none``) gets the reference (3), (4) and the torque (8)
  from the kernel around one RNEA call; terms that are not the kernel's (a scaler
  with its own KBE) are copied into its buffers first.  Any scaler runs.
* The log is the run's one preallocated table; the kernel writes row k once.

It runs in the compiled plant loop (:meth:`atls.sim.plant.Plant.run_compiled`), called
before each period's first physics step.  ``IMPLEMENTATION`` is ``"C"`` when
``atls.sim._ccycle`` imports, carries this module's ``CYCLE_VERSION``, the layouts it
relies on hold (``PathSample``, ``Bounds``, the log's signals) and it gives the
reference's bits on a check, run once on first use (the first cycle built or the first read of
``IMPLEMENTATION``); otherwise a :class:`CycleFallbackWarning`
says why (``C_CYCLE_PROBLEM``) and runs use the reference cycle.
``ATLS_PURE_PYTHON=1`` selects the reference cycle without a warning.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np
import pinocchio as pin

from atls.core import compiled
from atls.core.bounds import KBE, CTTerms, ReferenceEvaluator, acceleration_bounds, velocity_bound
from atls.core.dynamics import Limits, RneaModels
from atls.core.filter import Bounds
from atls.core.scaler import TIMED_MASK, PathSample, Scaler, ScalerError, blame, sample_problem, scaler_kbe
from atls.sim.control import ComputedTorque
from atls.sim.log import SCALARS, VECTORS, Log
from atls.sim.noise import NoiseSpec, Sensor

__all__ = ["LeanCycle", "KernelBuffers", "KERNEL_CONSTRAINTS", "IMPLEMENTATION", "C_CYCLE_PROBLEM", "CYCLE_VERSION", "CycleFallbackWarning"]

CYCLE_VERSION = 2
"""The version of the kernel's interface; ``atls/sim/_ccycle.c`` carries the same number."""

_SIGNALS = ("t", "r", "rdot", "x", "xdot", "xddot", "u_min", "u_max", "v_min", "v_max", "infeasible",
            "q", "qdot", "q_meas", "qdot_meas", "q_d", "qdot_d", "qddot_d", "tau_cmd", "tau")
"""The log signals the kernel writes, in the order of its column table."""


class CycleFallbackWarning(compiled.FallbackWarning):
    """The lean control cycle was expected but is not used; the (identical, slower) reference cycle runs."""


@dataclass(frozen=True)
class KernelBuffers:
    """What an ``atls.sim._ccycle.Kernel`` is built on, by name (its keyword arguments): the log
    table and its shape, the clock, MuJoCo's qpos, qvel and ctrl, the cycle's buffers (``g``, ``v``,
    ``a``, ``q``, ``qdot``, ``b1``, ``b2``), the sensor's draws, the controller's constants
    (``controller``: kp, kv, friction, tau_min, tau_max as rows; ``last``: the sensor's fallback;
    ``tau``: the held torque), the actuator map, the log's columns and the bounds type."""

    n: int
    n_samples: int
    width: int
    t0: float
    T: float
    table: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    g: np.ndarray
    v: np.ndarray
    a: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    noise_q: np.ndarray | None
    noise_qdot: np.ndarray | None
    dropped: np.ndarray | None
    controller: np.ndarray
    last: np.ndarray
    tau: np.ndarray
    saturate: bool
    joints: list[int]
    gears: list[float]
    columns: list[int]
    bounds_type: type

    def kernel(self, module):
        """``module.Kernel`` on these buffers (each passed by its name)."""
        return module.Kernel(**{f.name: getattr(self, f.name) for f in fields(self)})


def _make_kernel(module, log: Log, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, buffers: list[np.ndarray],
                 sensor: Sensor, controller: ComputedTorque, joints: list[int], gears: list[float], T: float,
                 t0: float):
    """An ``atls.sim._ccycle.Kernel`` on the run's log table, MuJoCo's qpos, qvel and ctrl, the cycle's
    ``buffers`` (g, v, a, q, qdot, b1, b2), the sensor's draws and the controller's constants."""
    ctl = np.vstack([controller.kp, controller.kv, controller.dynamics.friction, controller.tau_min,
                     controller.tau_max])
    columns = [log.column(s) for s in _SIGNALS[: len(SCALARS)]]
    columns += [log.column(v).start for v in _SIGNALS[len(SCALARS):]]
    g, v, a, q, qdot, b1, b2 = buffers
    noise_q, noise_qdot, dropped = sensor.draws
    return KernelBuffers(n=log.n, n_samples=log.n_samples, width=log.table.shape[1], t0=float(t0), T=float(T),
                         table=log.table, qpos=qpos, qvel=qvel, ctrl=ctrl, g=g, v=v, a=a, q=q, qdot=qdot, b1=b1, b2=b2,
                         noise_q=noise_q, noise_qdot=noise_qdot, dropped=dropped, controller=ctl,
                         last=np.vstack(sensor.fallback), tau=controller.tau, saturate=controller.saturate,
                         joints=joints, gears=gears, columns=columns, bounds_type=Bounds).kernel(module)


KERNEL_CONSTRAINTS = ("joint_torque", "joint_velocity")
"""The constraint kinds the kernel computes, in order: (6) and (7).  A KBE with others (the third-order
issue's acceleration, jerk, torque rate, tool speed) runs its own evaluator in the lean cycle too,
its terms copied into the kernel, until the kernel computes them."""


def _kernel_kbe(scaler: Scaler) -> tuple[object, KBE] | None:
    """The scaler's KBE (its ``kbe``, :class:`atls.core.scaler.Scaler`) and the second-order :class:`KBE` in it
    (the KBE itself, or the ``kbe`` a third-order :class:`atls.core.kbe3.KBE3` holds for the torque and
    velocity bounds), when the kernel can evaluate that one: the reference evaluator (not one of its own), the
    kernel's constraints and a dynamics model whose RNEA the kernel's evaluator calls
    (:class:`atls.core.dynamics.RneaModels`)."""
    outer = scaler_kbe(scaler)
    kbe = outer if isinstance(outer, KBE) else getattr(outer, "kbe", None)
    if not isinstance(kbe, KBE) or type(kbe.evaluator) is not ReferenceEvaluator:
        return None
    if kbe.kinds() != KERNEL_CONSTRAINTS or not isinstance(kbe.dynamics, RneaModels):
        return None
    if outer is not kbe and not callable(getattr(outer, "using", None)):
        return None
    return outer, kbe


class _KernelEvaluator:
    """A KBE's evaluation through the lean cycle's kernel, the same bits as :class:`ReferenceEvaluator`:
    ``Gamma(x)``, ``b1 = H Gamma'`` (10) and the model terms of ``b2`` (11) by Pinocchio, then
    (11)-(15) for the kernel's constraints in C, on the kernel's buffers (``terms``)."""

    def __init__(self, kbe: KBE, kernel, terms: CTTerms, a: np.ndarray) -> None:
        path_eval, pre, bounds, rnea = kbe.path.evaluate, kernel.pre, kernel.bounds, pin.rnea
        m, d, mh, dh = kbe.dynamics.rnea_models()
        g, v, zero = terms.g, terms.qdot_d, np.zeros(len(a))
        g0, g1 = g[0], g[1]

        def evaluate(x: float, xdot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds:
            path_eval(x, g)
            pre(xdot)
            return bounds(rnea(mh, dh, g0, zero, g1), rnea(m, d, g0, v, a), q, qdot)

        self.evaluate = evaluate
        self.terms = lambda: terms


class LeanCycle:
    """The lean cycle of one run: ``with LeanCycle(...) as cycle: plant.run_compiled(cycle.control(), ...)``.

    Built after the plant, sensor, controller and scaler are reset; leaving the ``with`` block
    gives the scaler back its own KBE, the counters (``sensor.dropouts``,
    ``controller.held``) and the rows written (``log.length``), also on error.
    """

    def __init__(self, scaler: Scaler, path, controller: ComputedTorque, sensor: Sensor, log: Log, data,
                 actuator_joint: np.ndarray, actuator_gear: np.ndarray, T: float, t0: float = 0.0) -> None:
        _ccycle, _, problem = _settled()
        if _ccycle is None:
            raise RuntimeError(f"the lean control cycle is not available: {problem or 'ATLS_PURE_PYTHON'}")
        n = log.n
        self.scaler, self.path, self.controller, self.sensor, self.log = scaler, path, controller, sensor, log
        self.g = np.zeros((3, n))
        self.v, self.a, self.q, self.qdot, self.b1, self.b2 = (np.zeros(n) for _ in range(6))
        self.terms = CTTerms(self.g, self.v, self.b1, self.b2)
        self.kernel = _make_kernel(_ccycle, log, data.qpos, data.qvel, data.ctrl,
                                   [self.g, self.v, self.a, self.q, self.qdot, self.b1, self.b2], sensor, controller,
                                   [int(j) for j in actuator_joint], [float(x) for x in actuator_gear], T, t0)
        found = _kernel_kbe(scaler)
        self.outer, self.kbe = found if found is not None else (None, None)
        """The scaler's KBE and the second-order KBE in it, when the kernel computes that one
        (:func:`_kernel_kbe`), else ``None``."""
        self.sample_ns: list[int] = []
        """The durations of the timed ``sample`` calls (one in ``TIMED_MASK + 1``) [ns]."""

    def __enter__(self) -> "LeanCycle":
        if self.kbe is not None:
            kbe = self.kbe
            self.kernel.use_kbe(np.vstack([kbe.kp, kbe.kv, kbe.dynamics.friction, kbe.tau_min, kbe.tau_max,
                                           kbe.qdot_min, kbe.qdot_max]))
            # the scaler's ``kbe`` (Scaler protocol) is, for the run, the same KBE built with the kernel's evaluator
            self.scaler.kbe = self.outer.using(lambda same: _KernelEvaluator(same, self.kernel, self.terms, self.a))
        return self

    def __exit__(self, *exc) -> None:
        if self.kbe is not None:
            self.scaler.kbe = self.outer
        self.sensor.dropouts += self.kernel.dropouts
        self.controller.held += self.kernel.held
        self.log.length = self.kernel.k

    def control(self) -> Callable[[], None]:
        """The per-sample callable (no argument) for :meth:`atls.sim.plant.Plant.run_compiled`."""
        kernel = self.kernel
        measure, finish, finish_command = kernel.measure, kernel.finish, kernel.finish_command
        reference = kernel.reference
        sample, path_eval, rnea, copyto = self.scaler.sample, self.path.evaluate, pin.rnea, np.copyto
        dyn = self.controller.dynamics
        m, d = dyn.model, dyn.data
        q, qdot, g, v, b1, b2, terms = self.q, self.qdot, self.g, self.v, self.b1, self.b2, self.terms
        a, g0 = self.a, self.g[0]
        scaler, timed, clock, mask, kind = self.scaler, self.sample_ns, time.perf_counter_ns, TIMED_MASK, PathSample

        def control() -> None:
            k, t = measure()
            try:  # free unless it raises (Python >= 3.11): a broken scaler fails its run, not the command
                if k & mask:
                    ps = sample(k, t, q, qdot)
                else:
                    t0 = clock()
                    ps = sample(k, t, q, qdot)
                    timed.append(clock() - t0)
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # SystemExit, GeneratorExit too: the plugin's, not the user's
                failure = blame(exc, scaler, "sample", k, t)
                if failure is exc:
                    raise
                raise failure from exc
            if type(ps) is not kind and not isinstance(ps, kind):
                raise ScalerError.returned(scaler, sample_problem(ps), k, t)
            try:
                given = ps.terms
                if given is terms:  # the kernel-evaluated KBE's: (9) on the kernel's own buffers
                    finish(ps)
                elif given is None:  # (3), (4), then (8) on one RNEA
                    path_eval(ps.x, g)
                    reference(ps.xdot, ps.xddot)
                    finish_command(ps, rnea(m, d, g0, v, a))
                else:  # another KBE's terms, copied in
                    copyto(g, given.g)
                    copyto(v, given.qdot_d)
                    copyto(b1, given.b1)
                    copyto(b2, given.b2)
                    finish(ps)
            except Exception as exc:  # a value the path or the kernel refuses: say which, if it is one
                problem = sample_problem(ps)
                if problem is None:
                    raise
                raise ScalerError.returned(scaler, problem, k, t) from exc

        return control


class _CheckDynamics:
    """The dynamics model :class:`ComputedTorque` sees in the check: the friction, and ``tau`` as
    :meth:`atls.sim.robots.InverseDynamics.tau` with the RNEA's value ``rn`` given."""

    def __init__(self, friction: np.ndarray) -> None:
        self.friction = friction
        self.rn = np.zeros_like(friction)

    def tau(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return self.rn + self.friction * v


class _Check:
    """A synthetic run of 3 joints and 6 samples through every branch of the kernel (noise, dropouts,
    a zero Gamma'_i, both torque laws, saturation), against the reference code, value by value."""

    n, ns, t0, T = 3, 6, 0.25, 1e-3

    def __init__(self, module) -> None:
        n, rng = self.n, np.random.default_rng(14)
        self.rng, self.log = rng, Log(self.ns, n, self.T, 1e-4)
        self.qpos, self.qvel, self.ctrl = rng.normal(size=n), rng.normal(size=n), np.zeros(n)
        self.sensor = Sensor(n, self.ns, NoiseSpec("uniform", 0.3, 0.5, seed=3, nan_rate=0.3))
        self.sensor.start(self.qpos, self.qvel)
        limits = Limits(-np.array([2.0, 3.0, 1.0]), np.array([2.5, 3.0, 1.5]), -np.ones(n), np.ones(n))
        self.ctl = ComputedTorque(_CheckDynamics(rng.normal(size=n)), limits, rng.uniform(1, 9, n),
                                  rng.uniform(1, 9, n))
        self.buffers = [np.zeros((3, n))] + [np.zeros(n) for _ in range(6)]
        self.kernel = _make_kernel(module, self.log, self.qpos, self.qvel, self.ctrl, self.buffers, self.sensor,
                                   self.ctl, [0, 1, 2], [1.0, 1.0, 1.0], self.T, self.t0)
        self.kp, self.kv, self.fric = rng.uniform(1, 9, n), rng.uniform(1, 9, n), rng.normal(size=n)
        self.lo, self.hi, self.vlo, self.vhi = [-1.0, -2.0, -0.5], [1.5, 2.0, 0.5], [-1.0] * n, [1.2] * n
        self.kernel.use_kbe(np.vstack([self.kp, self.kv, self.fric, self.lo, self.hi, self.vlo, self.vhi]))

    def run(self) -> str | None:
        for k in range(self.ns):
            problem = self.sample(k)
            if problem is not None:
                return problem
        return None if self.kernel.dropouts == self.sensor.dropouts else "the dropout count"

    def sample(self, k: int) -> str | None:
        g, v, a, q, qdot, b1, b2 = self.buffers
        kernel, rng, log = self.kernel, self.rng, self.log
        t = self.t0 + k * self.T
        mq, mqd = self.sensor.measure(k, self.qpos, self.qvel)
        if kernel.measure() != (k, t) or q.tobytes() != mq.tobytes() or qdot.tobytes() != mqd.tobytes():
            return "the measurement"
        g[:] = rng.normal(size=(3, self.n))
        g[1, k % self.n] = 0.0
        xdot, xddot, h, rn = float(rng.normal()), 50 * float(rng.normal()), rng.normal(size=self.n), \
            rng.normal(size=self.n)
        kernel.pre(xdot)
        b = kernel.bounds(h, rn, q.copy(), qdot)
        w2 = rn + self.fric * (g[1] * xdot)  # the KBE's arithmetic (atls.core.bounds.KBE.evaluate)
        w2 += (g[0] - q) * self.kp
        w2 += (g[1] * xdot - qdot) * self.kv
        want = acceleration_bounds(h.tolist(), w2.tolist(), self.lo, self.hi) + (
            0.0, velocity_bound(g[1].tolist(), self.vlo, self.vhi))
        if type(b) is not Bounds or b1.tobytes() != h.tobytes() or b2.tobytes() != w2.tobytes() \
                or np.array(b).tobytes() != np.array(want).tobytes():
            return "the KBE's b2 (11) or bounds (12)-(15)"
        ps = PathSample(0.1 * k, xdot, xddot, 0.2, 0.3, b, k == 2, None)
        qdd = g[2] * (xdot * xdot)  # atls.core.paths.joint_reference's (4)
        qdd += g[1] * xddot
        if k % 2:
            kernel.finish(ps)
            tc = ComputedTorque.command_from_terms(h, w2, xddot)
        else:
            kernel.reference(xdot, xddot)
            kernel.finish_command(ps, rn)
            self.ctl.dynamics.rn = rn
            tc = self.ctl.command(np.stack([g[0], g[1] * xdot, qdd]), q, qdot)
        tau = self.ctl.saturated(tc)
        row = log.table[k]
        scalars = np.array([t, 0.2, 0.3, 0.1 * k, xdot, xddot, *b, 1.0 if k == 2 else 0.0])
        pairs = [(row[log.column("tau_cmd")], tc), (row[log.column("qddot_d")], qdd), (row[log.column("tau")], tau),
                 (self.ctrl, tau), (row[: len(SCALARS)], scalars), (row[log.column("q_meas")], q)]
        if any(x.tobytes() != y.tobytes() for x, y in pairs):
            return "the torque (8)/(9), the saturation (6) or the log row"
        return None


def _load_kernel():
    """``(atls.sim._ccycle or None, implementation name, problem)``: the kernel when it is usable."""
    _ccycle, problem = compiled.load("sim._ccycle", "CYCLE_VERSION", CYCLE_VERSION)
    if _ccycle is None:
        return None, "Python", problem
    layout = (PathSample._fields[:7] == ("x", "xdot", "xddot", "r", "rdot", "bounds", "infeasible")
              and Bounds._fields == ("u_min", "u_max", "v_min", "v_max") and set(_SIGNALS) == set(SCALARS + VECTORS)
              and CTTerms._fields == ("g", "qdot_d", "b1", "b2"))
    if not layout:
        return None, "Python", "the PathSample, Bounds or log layout is not the one atls.sim._ccycle was written for"
    try:
        problem = _Check(_ccycle).run()
    except Exception as e:  # noqa: BLE001 - a kernel that raises on the check is not usable either
        problem = f"{type(e).__name__}: {e}"
    if problem is not None:
        return None, "Python", (f"atls.sim._ccycle gives other bits than the reference cycle ({problem}; compiled "
                                "with floating-point contraction or fast-math? it needs -ffp-contract=off)")
    return _ccycle, "C", None


# IMPLEMENTATION, C_CYCLE_PROBLEM (and _ccycle): plain module attributes once the check has run, on the
# first call of _settled() or the first read of one of them (atls.core.compiled.settle)
_settled, __getattr__ = compiled.settled_on_first_use(
    globals(), ("_ccycle", "IMPLEMENTATION", "C_CYCLE_PROBLEM"), _load_kernel,
    "runs use the reference control cycle", CycleFallbackWarning)
