"""A scaler's failures on one experiment, in words, from the figures its runs already computed.

``explain(entry, nominal, noisy, info)`` turns the noise-free run's row (where and by
how much ``xdot^+`` was left, where the torque command crossed its bound, the empty
acceleration ranges met, the completion, the samples a real controller would reject) and the
noisy runs' rows into sentences such as "left the velocity bound xdot+(x) for 1.04 s, first at
t = 0.61 s (x = 1.22 rad); worst by 23 % (0.121 rad/s over it) at t = 0.83 s (x = 1.9 rad)".
A clean run gives none.
"""

from __future__ import annotations

from typing import Any

from atls.bench import rules

__all__ = ["explain", "relative"]


def relative(r: float) -> str:
    """An excess relative to a bound, in words: ``23 %`` below 100 %, else ``to 13 times the bound``."""
    return f"by {100 * r:.3g} %" if r < 1 else f"to {1 + r:.3g} times the bound"


def _at(t: Any, x: Any, x_unit: str) -> str:
    t, x = rules.num(t), rules.num(x)
    if t is None:
        return ""
    where = "" if x is None else f" (x = {x:.4g}{'' if x_unit == '1' else ' ' + x_unit})"
    return f"t = {t:.3f} s{where}"


def _velocity(row: dict, xu: str) -> str:
    rate = "1/s" if xu == "1" else f"{xu}/s"
    text = (f"left the velocity bound xdot+(x) for {row['velocity_bound_left_s']:.3g} s, first at "
            f"{_at(row.get('velocity_bound_left_first_t'), row.get('velocity_bound_left_first_x'), xu)}")
    rel, exc = rules.num(row.get("velocity_bound_left_worst_rel")), rules.num(row.get("velocity_bound_left_worst_excess"))
    if rel is not None and exc is not None:
        text += (f"; worst {relative(rel)} ({exc:.3g} {rate} over it) at "
                 f"{_at(row.get('velocity_bound_left_worst_t'), row.get('velocity_bound_left_worst_x'), xu)}")
    return text


def _torque(row: dict, info) -> str:
    xu = info.units["x"]
    text = (f"the torque command (8) went beyond its bound (6) by more than {rules.TORQUE_CROSS_TOL:.0%} for "
            f"{row['torque_cross_s']:.3g} s, first at {_at(row.get('torque_cross_first_t'), row.get('torque_cross_first_x'), xu)}")
    rel = rules.num(row.get("torque_excess_rel"))
    if rel is not None:
        text += (f"; worst {relative(rel)} (joint {row.get('torque_excess_rel_joint')}) at "
                 f"{_at(row.get('torque_excess_rel_t'), row.get('torque_excess_rel_x'), xu)}")
        exc = rules.num(row.get("torque_excess"))
        if exc is not None:
            text += f", {exc:.3g} {info.units['tau']} over it at most"
    return text


_INTERFACE_PARTS = (("tau_rate", "the torque rate"), ("jerk", "the reference jerk"),
                    ("accel", "the reference acceleration"))


def _interface(row: dict) -> str:
    """The samples a real controller would reject, and by how much each limit was passed."""
    parts = []
    for key, what in _INTERFACE_PARTS:
        count, ratio = rules.num(row.get(f"{key}_rejected")) or 0, rules.num(row.get(f"{key}_max_ratio"))
        if count > 0 and ratio is not None:
            parts.append(f"{what} in {int(count)} (up to {ratio:.3g} times its limit)")
    return (f"a real controller would reject {int(rules.num(row.get('interface_rejected')) or 0)} samples, beyond "
            f"the robot's interface limits by more than {rules.INTERFACE_TOL:.0%}: " + ", ".join(parts))


def _infeasible(row: dict) -> str | None:
    s = rules.num(row.get("infeasible_s")) or 0.0
    if s <= 0:
        return None
    first = rules.num(row.get("first_infeasible_t"))
    return (f"met an empty acceleration range (U+ < U-) for {s:.3g} s"
            + (f", first at t = {first:.3f} s" if first is not None else "") + " (the filter then takes the midpoint)")


def _lost(entry: dict, info) -> str | None:
    if not entry["path_lost"]:
        return None
    if not entry["completed"]:
        return f"did not reach the end of the path within the experiment's {info.duration:g} s"
    e = rules.num(entry.get("e_max"))
    if e is None:  # an ok run's e_max is finite (atls.sweep.worker)
        return None
    q = info.units["q"]
    return (f"lost the path: e_max {e:.3g} {q}, above the threshold {info.threshold:.3g} {q} "
            f"({rules.PATH_LOST_FRACTION:.0%} of the path's size in joint space, {info.path_size:.3g} {q})")


def _noisy(entry: dict, noisy: list[dict], info) -> list[str]:
    out = []
    bad = [r for r in noisy if r.get("status") != "ok"]
    if bad:
        out.append(f"{len(bad)} of {len(noisy)} noisy runs failed: {bad[0].get('error')}")
    worst = rules.num(entry.get("e_max_worst"))
    if noisy and entry["tier"] < rules.LOST and worst is not None and worst > info.threshold:
        q = info.units["q"]
        out.append(f"with noise the worst e_max over {len(noisy) - len(bad)} seeds, {worst:.3g} {q}, is above the "
                   f"path-lost threshold {info.threshold:.3g} {q}")
    return out


def explain(entry: dict[str, Any], nominal: dict | None, noisy: list[dict], info) -> list[str]:
    """The failures of one (experiment, scaler) in words (empty when there are none)."""
    if nominal is None:
        return ["the noise-free run is missing from the table"] + _noisy(entry, noisy, info)
    if nominal.get("status") != "ok":
        return [f"the noise-free run failed: {nominal.get('error')}"] + _noisy(entry, noisy, info)
    out = [_lost(entry, info), entry["velocity_left"] and _velocity(nominal, info.units["x"]),
           entry["torque_crossed"] and _torque(nominal, info),
           entry.get("interface_crossed") and _interface(nominal), _infeasible(nominal)]
    return [s for s in out if s] + _noisy(entry, noisy, info)
