"""What third-order constraints ask of the robot model besides eq. (5): its RNEA derivatives and a frame's
Jacobian, by Pinocchio (:class:`InverseDynamics3`, :class:`atls.core.constraints.Dynamics3`).

Along a motion the torque of (5) changes at ``tau_dot = M qdddot + dtau/dq qdot + dtau/dqdot qddot``
(Pinocchio's ``computeRNEADerivatives`` gives the three matrices; the viscous friction ``F qdot`` adds
``F`` to ``dtau/dqdot``), and the tool frame moves at ``J_lin(q) qdot``.

Pinocchio 4.1's ``computeRNEADerivatives`` writes the whole of ``data.M`` (both triangles, equal to
``crba``'s), as checked here; a build that wrote one triangle only would be found at construction
(:func:`fills_lower_triangle`) and mirrored at each call.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from atls.sim.robots import InverseDynamics, Robot

__all__ = ["InverseDynamics3", "fills_lower_triangle"]


def fills_lower_triangle(model: pin.Model, data: pin.Data) -> bool:
    """Whether ``pin.computeRNEADerivatives(model, data, ...)`` writes the strict lower triangle of
    ``data.M`` too (it is filled with NaN first, then computed at the neutral configuration at rest)."""
    zero = np.zeros(model.nv)
    data.M[:, :] = np.nan
    pin.computeRNEADerivatives(model, data, pin.neutral(model), zero, zero)
    return not bool(np.isnan(np.tril(data.M, -1)).any())


class InverseDynamics3(InverseDynamics):
    """:class:`~atls.sim.robots.InverseDynamics` (eq. (5), the same constructor and model) with what the
    third-order constraints need: :meth:`rnea_derivatives` and :meth:`tool_jacobian`.

    Each runs on a Pinocchio data of its own, so that neither disturbs the arrays ``tau`` and
    ``inertia_times`` work on; the results are buffers allocated here once (valid until the next call).
    """

    def __init__(self, robot: Robot, mass_scale: float = 1.0, friction_scale: float = 1.0) -> None:
        super().__init__(robot, mass_scale, friction_scale)
        n = robot.n
        self.data_d = self.model.createData()
        self.data_j = self.model.createData()
        # views into data_d's matrices (Pinocchio sizes them once, in createData): read without a copy
        self._dtau_dq, self._dtau_dv_pin, self._m = self.data_d.dtau_dq, self.data_d.dtau_dv, self.data_d.M
        self._dtau_dv = np.zeros((n, n))
        self._dtau_dv_diag = self._dtau_dv.reshape(-1)[:: n + 1]  # a writable view of the diagonal
        self._full_m = fills_lower_triangle(self.model, self.data_d)
        self._lower = np.tril_indices(n, -1)

    def rnea_derivatives(self, q: np.ndarray, v: np.ndarray,
                         a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dtau/dq, dtau/dv, M)`` of ``tau(q, v, a) = rnea(q, v, a) + F v`` at the joint positions ``q``,
        velocities ``v`` and accelerations ``a`` (shape ``(n,)``): three ``(n, n)`` arrays, ``dtau/dv`` with
        the friction ``F`` on its diagonal and ``M = dtau/da`` the full symmetric mass matrix (this
        object's buffers, valid until the next call)."""
        pin.computeRNEADerivatives(self.model, self.data_d, q, v, a)
        m = self._m
        if not self._full_m:
            m[self._lower] = m.T[self._lower]
        np.copyto(self._dtau_dv, self._dtau_dv_pin)
        self._dtau_dv_diag += self.friction
        return self._dtau_dq, self._dtau_dv, m

    def tool_jacobian(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """The linear-velocity Jacobian ``J_lin(q)`` of the Pinocchio frame ``frame_id`` at the joint positions
        ``q``, in the world's axes (``LOCAL_WORLD_ALIGNED``): the frame's origin moves at ``J_lin qdot``
        [m/s]; shape ``(3, n)``, the first rows of the array Pinocchio returns."""
        return pin.computeFrameJacobian(self.model, self.data_j, q, frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
