"""``atls list``: what an installation offers, built-ins and plugins alike."""

from __future__ import annotations

import inspect
import tomllib

from atls import data

__all__ = ["listing"]


def _experiments() -> list[str]:
    out = []
    for name in data.experiment_names():
        try:
            doc = tomllib.loads(data.experiment_file(name).read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            out.append(f"  {name:28s} (cannot be read: {exc})")
            continue
        kind = "suite" if "suite" in doc else ("experiment + sweep" if "sweep" in doc else "experiment")
        what = doc.get("suite", doc.get("experiment", {})).get("description", "")
        out.append(f"  {name:28s} {kind:19s} {what}")
    return out


def _aliases() -> list[str]:
    from atls import robot_data

    return [f"  {robot_data.PREFIX}{name:10s} {a.urdf}" + (f" (welded: {', '.join(a.fixed_joints)})"
                                                           if a.fixed_joints else "")
            for name, a in robot_data.ALIASES.items()]


def _kinds(registry) -> list[str]:
    out = []
    plugins = set(registry.plugin_names())
    for name in registry.names():
        try:
            obj = registry.resolve(name)
            params = [p for p in inspect.signature(obj).parameters if p != "robot"]
            text = f"({', '.join(params)})"
        except Exception as exc:  # a broken plugin is listed with its reason
            text = f"cannot be loaded: {exc}"
        out.append(f"  {name:28s} {'plugin ' if name in plugins else ''}{text}")
    return out


def _scalers() -> list[str]:
    from atls import scalers

    out = []
    plugins = set(scalers.REGISTRY.plugin_names())
    for name in scalers.names():
        try:
            declared = scalers.options_of(name)
        except scalers.UnknownName as exc:
            out.append(f"  {name:28s} cannot be loaded: {exc}")
            continue
        origin = "plugin" if name in plugins else "built-in"
        if declared is None:
            out.append(f"  {name:28s} {origin}; options passed unchanged (none declared)")
            continue
        out.append(f"  {name:28s} {origin}" + ("" if declared else "; no options"))
        out += [f"      {line}" for line in (o.describe() for o in declared)]
    for name, why in sorted(scalers.unavailable().items()):
        out.append(f"  {name:28s} unavailable: {why}")
    return out


def listing() -> str:
    """The built-in experiments and models, the scalers (with their options, plugins included, and
    why any cannot load), the path and time-law kinds."""
    from atls import paths, timelaws

    parts = [
        "experiments (atls run NAME):", *_experiments(), "",
        "models ([robot] model = NAME, a .xml or .urdf file, or example-robot-data:ALIAS or :PATH):",
        *(f"  {m}" for m in data.model_names()), *_aliases(), "",
        "scalers ([[run]] scaler = NAME, atls compare --scalers NAME,...; or package.module:attribute):",
        *_scalers(), "",
        "path kinds ([path] kind = NAME):", *_kinds(paths.KINDS), "",
        "time-law kinds ([timelaw] kind = NAME):", *_kinds(timelaws.KINDS),
    ]
    return "\n".join(parts)
