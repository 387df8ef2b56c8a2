"""Components by name: each package's registry, and plugins from other packages.

A component class registers itself beside its own code (``@CONTROLLERS.register``), by
its ``name``; the scenario loader, the command line, sweeps and the generated docs only
look it up. A controller or joint model from another installed package registers through
a Python entry point (like qpsolvers' solvers or pytest's plugins), so that it is
selectable by name without editing flexarm::

    # the plugin's pyproject.toml
    [project.entry-points."flexarm.controllers"]
    computed_torque = "my_package.controllers:ComputedTorque"

The entry point's value is the class; its name is the class's own ``name`` attribute,
which the entry point's name must repeat (a plugin that disagrees is refused, naming
both). Entry points are read once, on the first lookup.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Iterator
from importlib.metadata import entry_points
from types import ModuleType
from typing import Generic, TypeVar, cast

from flexarm.errors import FlexarmError

T = TypeVar("T", bound=type)


class Registry(Generic[T]):
    """The components of one kind by name.

    Args:
        group: the entry point group plugins register in, e.g. ``"flexarm.controllers"``.
        what: what a component is called in messages, e.g. ``"controller"``.
        error: the error class for an unknown name or a bad plugin.
        base: the class every component subclasses (a plugin that does not is refused),
            or None.
    """

    def __init__(self, group: str, what: str, error: type[FlexarmError],
                 base: type | None = None) -> None:
        self.group = group
        self.what = what
        self.error = error
        self.base = base
        self._classes: dict[str, T] = {}
        self._plugins_loaded = False

    def register(self, cls: T) -> T:
        """Class decorator: add ``cls`` under its own ``name``; a name clash is an error.

        The name must be set in the class's own body: one inherited from a base (the
        base's, or ``Controller``'s placeholder) would register the class under the
        base's name, silently.
        """
        name = cls.__dict__.get("name")
        if not isinstance(name, str) or not name:
            raise self.error(
                f"{self.what} {_where(cls)} has no name of its own to register under: set "
                f"name = \"...\" in its class body (as a ClassVar[str])")
        known = self._classes.get(name)
        if known is not None and known is not cls:
            raise self.error(
                f"two {self.what}s are named {name!r}: {_where(known)} and {_where(cls)}")
        self._classes[name] = cls
        return cls

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        for point in entry_points(group=self.group):
            try:
                cls = point.load()
            except Exception as exc:  # a broken plugin names itself, whatever it raised
                raise self.error(
                    f"the {self.what} plugin {point.name!r} ({point.value}, entry point group "
                    f"{self.group}) cannot be loaded: {type(exc).__name__}: {exc}") from exc
            if not isinstance(cls, type):
                raise self.error(f"the {self.what} plugin {point.name!r} ({point.value}) is "
                                 f"not a class")
            if self.base is not None and not issubclass(cls, self.base):
                raise self.error(
                    f"the {self.what} plugin {point.name!r} ({point.value}) is not a "
                    f"{self.what}: {_where(cls)} does not subclass {_where(self.base)}")
            own = cls.__dict__.get("name")
            if isinstance(own, str) and own and own != point.name:
                raise self.error(
                    f"the {self.what} plugin {point.name!r} ({point.value}) is named "
                    f"{own!r} in its class: the entry point's name and the class's name "
                    f"select it, so they must be the same")
            self.register(cast(T, cls))
        self._plugins_loaded = True  # after every plugin: a refused one is refused again

    def names(self) -> tuple[str, ...]:
        """Every registered name, flexarm's own first, then plugins."""
        self._load_plugins()
        return tuple(self._classes)

    def get(self, name: str) -> T:
        """The class registered under ``name``.

        Raises:
            error: no component of that name, listing the known ones.
        """
        self._load_plugins()
        try:
            return self._classes[name]
        except (KeyError, TypeError):
            raise self.error(
                f"unknown {self.what} {name!r}; choose from {', '.join(self._classes)}"
            ) from None

    def __iter__(self) -> Iterator[tuple[str, T]]:
        self._load_plugins()
        return iter(list(self._classes.items()))


def import_submodules(package: ModuleType) -> None:
    """Import every module of a package, so that each one's components register.

    Adding a component is then one new file in its package.
    """
    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{package.__name__}.{info.name}")


def _where(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
