"""An experiment built from Python objects only: no TOML file, no dotted keys.

A planar 2R arm in a vertical plane on a joint spline, driven by a trapezoidal time-law too
demanding for its torque bounds; three runs: no scaler, the paper's filter, and the filter
with a 10 % torque margin and a controller whose masses are 5 % off.

    python examples/from_objects.py
"""

from __future__ import annotations

from atls import api

exp = api.experiment(
    "planar_2r_objects",
    description="the 2R arm on a spline, built from objects",
    duration=2.0, sample_time=1e-3,                                   # [s]
    robot=api.robot("planar_2r", tau_max=[80.0, 25.0], qdot_max=[2.0, 2.5]),  # [N m], [rad/s]
    controller=api.controller(kp=[400.0, 100.0], kv=[80.0, 20.0]),   # [1/s^2], [1/s]
    path=api.path("joint_spline", waypoints=[[-1.4, 0.6], [-0.3, 1.1], [0.6, 0.4], [1.2, -0.4]],  # [rad]
                  x_end=1.0, bc="clamped"),
    timelaw=api.timelaw("trapezoidal", end=1.0, velocity=2.0, accel=10.0),  # r: [1], [1/s], [1/s^2]
    runs=[
        api.run_spec("no_filter", "none"),
        api.run_spec("filter", "atls"),
        api.run_spec("filter_margin", "atls", torque_margin=0.1, mass_scale=1.05),
    ],
)

prepared = api.prepare(exp)          # robot, path, time-law and scalers: built and checked once
print(f"{exp.name}: {len(exp.runs)} runs of {exp.duration:g} s on {prepared.robot.n} joints")
for result in api.run_all(prepared):
    m = result.metrics
    done = f"completes in {m.t_complete:.3f} s" if m.t_complete is not None else "never completes"
    print(f"{result.spec.name:14s} e_max {m.e_max:.2e} rad, torque excess {m.torque_excess:6.2f} N m, {done}")
