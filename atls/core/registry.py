"""Names resolve in one place: a built-in, an installed entry point, or ``package.module:attribute``.

A :class:`Registry` holds one kind of thing (scalers, path kinds, time-law kinds).
``resolve(name)`` gives the object behind a name:

* a built-in, registered by the package itself (lazily: ``"module:attribute"``
  strings are imported on first use, so ``import atls`` stays light);
* an entry point of the registry's group (``atls.scalers``, ``atls.core.paths``,
  ``atls.core.timelaws``) declared by an installed package, its name the entry's name;
* a reference ``package.module:attribute`` to anything importable.

The same resolution runs in every process (a sweep's workers included), so a
name that works in ``atls run`` works in a sweep wherever the plugin is installed.
A name that resolves to nothing raises :class:`UnknownName`, whose message lists
the known names and why any built-in or plugin could not be loaded.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from typing import Any, Callable

from atls.core.errors import AtlsError

__all__ = ["Registry", "UnknownName", "import_reference"]


class UnknownName(AtlsError, LookupError):
    """A name that is neither a built-in, an entry point nor an importable reference (an atls error:
    where no caller turns it into a ConfigError naming the key, the command prints it, exit 2)."""

    def __init__(self, what: str, name: str, message: str) -> None:
        self.what, self.name, self.message = what, name, message
        super().__init__(message)

    def __str__(self) -> str:
        return self.message


def import_reference(ref: str) -> Any:
    """The object the reference ``ref`` = ``module:attribute`` names (``attribute`` may be dotted);
    a ValueError for a ``ref`` not of that form, ImportError / AttributeError where it names nothing."""
    module, _, attr = ref.partition(":")
    if not module or not attr:
        raise ValueError(f"{ref!r} is not of the form package.module:attribute")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


class Registry:
    """Names of one kind of object, with their built-ins and the entry-point group ``group``.

    ``load_builtins`` (called once, on first use) registers the package's own
    entries with :meth:`add` or :meth:`add_lazy`.
    """

    def __init__(self, what: str, group: str, load_builtins: Callable[["Registry"], None] | None = None) -> None:
        self.what = what
        self.group = group
        self._builtins: dict[str, Any] = {}
        self._lazy: dict[str, str] = {}
        self._problems: dict[str, str] = {}
        self._load = load_builtins
        self._loaded = load_builtins is None

    def add(self, name: str, obj: Any) -> None:
        """Register the built-in ``obj`` (a class or factory) under ``name``."""
        self._builtins[name] = obj

    def add_lazy(self, name: str, ref: str) -> None:
        """Register a built-in under ``name`` by its reference ``ref`` (``module:attribute``), imported
        on first use (so that the registry's import loads no library)."""
        self._lazy[name] = ref

    def discard(self, name: str) -> None:
        """Forget a name added with :meth:`add` (a test's temporary scaler)."""
        self._ensure()
        self._builtins.pop(name, None)

    def problem(self, name: str, why: str) -> None:
        """Record that the built-in or plugin ``name`` could not be loaded, and ``why`` (shown by
        ``atls list`` and errors)."""
        self._problems[name] = why

    def _ensure(self) -> None:
        if not self._loaded:
            self._loaded = True
            assert self._load is not None
            self._load(self)

    def _entry_points(self) -> dict[str, importlib.metadata.EntryPoint]:
        return {ep.name: ep for ep in importlib.metadata.entry_points(group=self.group)}

    def names(self) -> list[str]:
        """Built-in and installed names (references ``module:attribute`` are not listed)."""
        self._ensure()
        return sorted({*self._builtins, *self._lazy, *self._entry_points()})

    def builtin_names(self) -> list[str]:
        """The built-in names, sorted."""
        self._ensure()
        return sorted({*self._builtins, *self._lazy})

    def plugin_names(self) -> list[str]:
        """The names plugins declare (entry points), sorted; none is imported."""
        return sorted(self._entry_points())

    def problems(self) -> dict[str, str]:
        """Names that could not be loaded, with the reason; plugins are tried here."""
        self._ensure()
        for name, ep in self._entry_points().items():
            if name not in self._builtins and name not in self._problems:
                try:
                    ep.load()
                except Exception as exc:  # a broken plugin is reported, not fatal
                    self._problems[name] = f"plugin {ep.value}: {type(exc).__name__}: {exc}"
        return dict(self._problems)

    def known(self, name: str) -> bool:
        """Whether ``name`` resolves (a built-in, a plugin or a ``module:attribute`` reference)."""
        try:
            self.resolve(name)
        except UnknownName:
            return False
        return True

    def resolve(self, name: str) -> Any:
        """The object behind ``name``, or :class:`UnknownName`."""
        self._ensure()
        if name in self._builtins:
            return self._builtins[name]
        if name in self._lazy:
            obj = import_reference(self._lazy[name])
            self._builtins[name] = obj
            return obj
        eps = self._entry_points()
        if name in eps:
            try:
                obj = eps[name].load()
            except Exception as exc:
                raise UnknownName(self.what, name, f"{self.what} {name!r} (plugin {eps[name].value}) cannot be "
                                  f"loaded: {type(exc).__name__}: {exc}") from None
            self._builtins[name] = obj
            return obj
        if ":" in name:
            try:
                obj = import_reference(name)
            except (ImportError, AttributeError, ValueError) as exc:
                raise UnknownName(self.what, name, f"{self.what} {name!r} cannot be imported: "
                                  f"{type(exc).__name__}: {exc}") from None
            self._builtins[name] = obj
            return obj
        hint = "".join(f"; {n} {why}" for n, why in sorted(self._problems.items()))
        raise UnknownName(self.what, name, f"unknown {self.what} {name!r}; known: {', '.join(self.names())}"
                          f" (or a package.module:attribute reference){hint}")
