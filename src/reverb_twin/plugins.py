"""A user's own schemes and plants, registered by importing their module.

A module registers what it adds when it is imported (``register_scheme``, or an entry in
``reverb_twin.core.plants.PLANTS``). The command line imports the modules named by ``--import
MODULE``
and every module or callable of the ``reverb_twin.plugins`` entry-point group of the installed
packages (a callable is called once loaded), so a package can plug in with one line of its
``pyproject.toml``::

    [project.entry-points."reverb_twin.plugins"]
    my_schemes = "my_package.schemes"
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
from collections.abc import Callable, Iterable, Iterator, MutableMapping
from importlib import metadata
from typing import Any

GROUP = "reverb_twin.plugins"

MODULE_FORM = "an absolute dotted module name, e.g. my_package.schemes"


class PluginError(ValueError):
    """A user's module failed: it cannot be imported, raised while importing, or one of its
    schedulers raised inside a run. The message names the module or scheme and the exception."""


def _failure(err: BaseException) -> str:
    """``err`` in one line: its type, then its message (if it has one)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


@contextlib.contextmanager
def user_code(what: str, passes: tuple[type[BaseException], ...] = ()) -> Iterator[None]:
    """Run a user's code: whatever it raises, an Exception or not (SystemExit from sys.exit(),
    GeneratorExit, a BaseException of its own), becomes a one-line :class:`PluginError`
    "WHAT raised TYPE: MESSAGE". KeyboardInterrupt, the user's own Ctrl-C, goes through, and so
    do the ``passes`` (refusals already in one line)."""
    try:
        yield
    except (KeyboardInterrupt, PluginError, *passes):
        raise
    except BaseException as err:
        raise PluginError(f"{what} raised {_failure(err)}") from None


def import_modules(names: Iterable[str], option: str = "--import") -> None:
    """Import each named module; a one-line :class:`PluginError` (naming ``option`` and the
    module) for a name that is not absolute, a module that cannot be imported, or one that raises
    anything while importing, sys.exit() included: a user's code may raise any exception, and
    none reaches the user as a traceback or a silent exit."""
    for name in names:
        if not (isinstance(name, str) and all(part.isidentifier() for part in name.split("."))):
            raise PluginError(f"{option} {name!r} is not a module name: allowed {MODULE_FORM}")
        with user_code(f"{option} {name}: importing it"):
            try:
                importlib.import_module(name)
            except ImportError as err:
                raise PluginError(f"{option} {name}: cannot import it ({err})") from None


def load_entry_points(group: str = GROUP) -> list[str]:
    """Load every plugin of the entry-point ``group`` (calling those that are callables);
    returns their names. A plugin that cannot be imported, or raises while it is imported or
    called, is a one-line :class:`PluginError` naming it and the exception."""
    loaded = []
    for entry in metadata.entry_points(group=group):
        where = f"plugin {entry.name!r} ({entry.value})"
        with user_code(f"{where}: importing it"):
            try:
                plugin = entry.load()
            except ImportError as err:
                raise PluginError(f"{where} cannot be imported: {err}") from None
        if callable(plugin):
            with user_code(f"{where}: calling it"):
                plugin()
        loaded.append(entry.name)
    return loaded


def guarded(scheduler: Callable[..., Any], scheme: str) -> Callable[..., Any]:
    """``scheduler`` of a user's ``scheme``, whose exceptions become a one-line
    :class:`PluginError` naming the scheme and the exception."""

    @functools.wraps(scheduler)
    def schedule(*args: Any, **kwargs: Any) -> Any:
        with user_code(f"scheme {scheme!r}: its scheduler"):
            return scheduler(*args, **kwargs)

    return schedule


def guard_schemes(registry: MutableMapping[str, Any], names: Iterable[str]) -> None:
    """Guard the schedulers of the schemes ``names`` of ``registry`` (the schemes a user's
    modules registered; a scheme is a dataclass with a ``scheduler`` field) with
    :func:`guarded`."""
    for name in names:
        scheme = registry[name]
        registry[name] = dataclasses.replace(scheme, scheduler=guarded(scheme.scheduler, name))


def load_plugins(modules: Iterable[str], registry: MutableMapping[str, Any]) -> None:
    """What a process does first (the command line, a worker): load the entry points, import
    ``modules`` (``--import``), then guard the schedulers of the schemes they added to the
    scheme ``registry`` (:func:`guard_schemes`)."""
    before = set(registry)
    load_entry_points()
    import_modules(modules)
    guard_schemes(registry, [name for name in registry if name not in before])
