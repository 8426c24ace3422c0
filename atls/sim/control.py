"""Computed-torque control (8) with torque saturation (6), as a MuJoCo control callback.

This is the reference control cycle (:mod:`atls.sim.cycle` is the same cycle with its
arithmetic in C, bit for bit).  :class:`ControlCallback` is the 1 kHz
sample-and-hold controller: it has the
``(model, data)`` signature of ``mujoco.set_mjcb_control``, recomputes only at
its sampling instants and holds ``data.ctrl`` in between.  MuJoCo calls it once
per forward pass: once per step under Euler, four times under RK4 (at t, t+h/2,
t+h/2, t+h).  Two tests decide whether a call is a sampling instant:
the model's clock sensor equals ``data.time`` only in the forward pass that
starts a step (the RK4 stages skip sensors, so the call at t+h, which has the
same time as the next sample, still sees the stale clock), and a sample
counter against ``data.time`` with a tolerance of a quarter physics step.
A loop that calls the controller itself, before each period's first physics step,
calls :meth:`ControlCallback.sample_now` instead (no tests).
"""

from __future__ import annotations

import math
import time

import numpy as np

from atls.core.dynamics import Limits
from atls.core.paths import GeometricPath, joint_reference
from atls.core.scaler import TIMED_MASK, PathSample, Scaler, ScalerError, blame, sample_problem
from atls.sim.log import VECTORS, Log
from atls.sim.noise import Sensor
from atls.sim.robots import InverseDynamics

__all__ = ["ComputedTorque", "ControlCallback"]


class ComputedTorque:
    """Eq. (8): ``tau = H(q_d) qddot_d + c(q_d, qdot_d) + F qdot_d + g(q_d) + Kp e + Kv edot``,
    ``e = q_d - q``; then (6): each ``tau_i`` clipped to ``[tau_min_i, tau_max_i]``.
    """

    def __init__(self, dynamics: InverseDynamics, limits: Limits, kp: np.ndarray, kv: np.ndarray,
                 saturate: bool = True) -> None:
        self.dynamics = dynamics
        self.kp = np.asarray(kp, dtype=float)
        self.kv = np.asarray(kv, dtype=float)
        self.tau_min = limits.tau_min.copy()
        self.tau_max = limits.tau_max.copy()
        self.saturate = saturate
        self.tau = np.zeros(len(self.kp))
        self.held = 0

    def command(self, ref: np.ndarray, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """The unsaturated torque (8) as a new array; ``ref = [q_d, qdot_d, qddot_d]``."""
        tau = self.dynamics.tau(ref[0], ref[1], ref[2])
        tau += self.kp * (ref[0] - q)
        tau += self.kv * (ref[1] - qdot)
        return tau

    @staticmethod
    def command_from_terms(b1: np.ndarray, b2: np.ndarray, xddot: float) -> np.ndarray:
        """The same law (8) written as (9), ``tau = b1 xddot + b2``, from terms a KBE computed
        at this sample (the paper's point that the KBE reuses the controller's terms)."""
        return b1 * xddot + b2

    def saturated(self, tau_cmd: np.ndarray) -> np.ndarray:
        """Eq. (6), into the reused buffer ``self.tau``.  A non-finite command (which no
        finite measurement should give) holds the previous sample's torque instead, so
        that NaN never reaches the plant; ``held`` counts such samples."""
        out = self.tau
        if not math.isfinite(tau_cmd.dot(tau_cmd)):
            self.held += 1
            return out
        if self.saturate:
            np.minimum(tau_cmd, self.tau_max, out=out)
            np.maximum(out, self.tau_min, out=out)
        else:
            np.copyto(out, tau_cmd)
        return out


class ControlCallback:
    """Sample-and-hold controller: scaler -> path -> computed torque -> ``data.ctrl``, and the log row.

    ``actuator_joint[a]`` and ``actuator_gear[a]`` map joint torques to the
    controls of the model's motors (``ctrl[a] = tau[j] / gear``).
    """

    def __init__(
        self,
        scaler: Scaler,
        path: GeometricPath,
        controller: ComputedTorque,
        sensor: Sensor,
        log: Log,
        T: float,
        h: float,
        clock_adr: int,
        actuator_joint: np.ndarray,
        actuator_gear: np.ndarray,
        t0: float = 0.0,
    ) -> None:
        self.scaler = scaler
        self.path = path
        self.controller = controller
        self.sensor = sensor
        self.log = log
        self.T = T
        self.tol = 0.25 * h
        self.clock_adr = clock_adr
        self.t0 = t0
        n = path.n
        self._identity = bool(
            np.array_equal(actuator_joint, np.arange(n)) and np.all(actuator_gear == 1.0)
        )
        self.actuator_joint = np.asarray(actuator_joint)
        self.actuator_gear = np.asarray(actuator_gear, dtype=float)
        self._g = np.zeros((3, n))
        self._ref = np.zeros((3, n))
        self._cols = tuple(log.column(name) for name in VECTORS)
        self.k = 0
        self.calls = 0
        self.sample_ns: list[int] = []
        """The durations of the timed ``sample`` calls (one in ``TIMED_MASK + 1``) [ns]."""

    def __call__(self, model, data) -> None:
        self.calls += 1
        t = data.time
        if data.sensordata[self.clock_adr] != t:
            return  # an RK4 intermediate stage: hold
        k = self.k
        if k >= self.log.n_samples or t < self.t0 + k * self.T - self.tol:
            return  # between sampling instants: hold
        self.sample_now(data)

    def sample_now(self, data) -> None:
        """Sample ``k = self.k`` at once, without the two tests of :meth:`__call__`: what a loop that
        calls the controller itself before each period's first physics step runs
        (:meth:`atls.sim.plant.Plant.run_compiled`); the state it reads is the one the callback would see."""
        k = self.k
        t = self.t0 + k * self.T  # the sampling instant itself, not MuJoCo's accumulated time
        qpos, qvel = data.qpos, data.qvel
        q, qdot = self.sensor.measure(k, qpos, qvel)
        ps = self._sample(k, t, q, qdot)
        ref = self._ref
        try:
            terms = ps.terms
            if terms is None:
                joint_reference(self.path, ps.x, ps.xdot, ps.xddot, self._g, ref)
                tau_cmd = self.controller.command(ref, q, qdot)
            else:
                g = terms.g
                ref[0] = g[0]
                ref[1] = terms.qdot_d
                np.multiply(g[2], ps.xdot * ps.xdot, out=ref[2])
                ref[2] += g[1] * ps.xddot
                tau_cmd = self.controller.command_from_terms(terms.b1, terms.b2, ps.xddot)
        except Exception as exc:  # a value the path refuses: say which, if it is one
            problem = sample_problem(ps)
            if problem is None:
                raise
            raise ScalerError.returned(self.scaler, problem, k, t) from exc
        tau = self.controller.saturated(tau_cmd)
        if self._identity:
            data.ctrl[:] = tau
        else:
            data.ctrl[:] = tau[self.actuator_joint] / self.actuator_gear

        log = self.log
        b = ps.bounds
        row = log.row(k)
        row[:11] = (t, ps.r, ps.rdot, ps.x, ps.xdot, ps.xddot, b[0], b[1], b[2], b[3], 1.0 if ps.infeasible else 0.0)
        c = self._cols
        row[c[0]] = qpos
        row[c[1]] = qvel
        row[c[2]] = q
        row[c[3]] = qdot
        row[c[4]] = ref[0]
        row[c[5]] = ref[1]
        row[c[6]] = ref[2]
        row[c[7]] = tau_cmd
        row[c[8]] = tau
        log.length = k + 1
        self.k = k + 1

    def _sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        """The scaler's sample ``k`` (timed when ``k & TIMED_MASK == 0``); what it raises told as the
        scaler's failure (:func:`atls.scalers.blame`), a :class:`ScalerError` when it returns what is
        not a PathSample."""
        try:
            if k & TIMED_MASK:
                ps = self.scaler.sample(k, t, q, qdot)
            else:
                t0 = time.perf_counter_ns()
                ps = self.scaler.sample(k, t, q, qdot)
                self.sample_ns.append(time.perf_counter_ns() - t0)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # SystemExit, GeneratorExit too: the plugin's, not the user's
            failure = blame(exc, self.scaler, "sample", k, t)
            if failure is exc:
                raise
            raise failure from exc
        if not isinstance(ps, PathSample):
            raise ScalerError.returned(self.scaler, sample_problem(ps), k, t)
        return ps
