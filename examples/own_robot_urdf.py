"""A robot of one's own from a URDF: loaded, checked, and run with and without the filter.

``my_arm/my_arm.urdf`` is the robot (3 moving joints, a jaw welded by ``fixed_joints``),
``my_arm/my_arm.toml`` the experiment.  At load MuJoCo and Pinocchio read the same URDF and
their mass matrices and bias terms are compared; the script prints how far they differ,
then e_max and the torque bound with and without the filter.

    python examples/own_robot_urdf.py
"""

from __future__ import annotations

from pathlib import Path

from atls import api

HERE = Path(__file__).resolve().parent


def main() -> None:
    prepared = api.prepare(api.load(HERE / "my_arm" / "my_arm.toml"))
    robot = prepared.robot
    c = robot.consistency
    print(f"{robot.name}: joints {', '.join(robot.joint_names)}; torque limits {robot.limits.tau_max.tolist()} N m")
    print(f"MuJoCo vs Pinocchio consistency: mass matrix {c.mass_rel:.2e}, bias terms {c.bias_rel:.2e} "
          f"(relative, {c.states} random states)")
    for result in api.run_all(prepared):
        m = result.metrics
        print(f"{result.spec.name:10s} e_max {m.e_max:.4g} rad, completed at {m.t_complete:.3f} s, "
              f"torque command beyond its bound for {m.torque_saturation_s:.3f} s (by at most {m.torque_excess:.3g} N m)")


if __name__ == "__main__":
    main()
