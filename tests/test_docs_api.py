"""Every public name of the package has a docstring, so the API reference (docs/api.md, one
page per module through autosummary) says what each is (issue 19)."""

import importlib
import inspect
import pkgutil

import pytest

import reverb_twin

# `python -m reverb_twin` runs the command line when imported; the CLI is documented from argparse
SKIPPED = {"reverb_twin.__main__"}


def public_modules() -> list[str]:
    names = [reverb_twin.__name__]
    for info in pkgutil.walk_packages(reverb_twin.__path__, prefix="reverb_twin."):
        if info.name not in SKIPPED and not any(p.startswith("_") for p in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def _defined_here(module, obj) -> bool:
    return (inspect.isclass(obj) or inspect.isfunction(obj)) and obj.__module__ == module.__name__


def public_objects(module) -> list[tuple[str, object]]:
    """The module's public classes and functions: those in ``__all__`` that it defines, or its
    non-underscore names defined in it; for each class, the public methods and properties it
    defines itself."""
    names = getattr(module, "__all__", None) or [n for n in vars(module) if not n.startswith("_")]
    found = []
    for name in names:
        obj = getattr(module, name)
        if not _defined_here(module, obj):
            continue
        found.append((name, obj))
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, staticmethod | classmethod):
                    member = member.__func__
                if inspect.isfunction(member) or isinstance(member, property):
                    found.append((f"{name}.{attr}", member))
    return found


def undocumented(module) -> list[str]:
    """The public names without a docstring; a method may take its base class's, as autodoc
    shows it (``inspect.getdoc`` looks it up the same way)."""
    return [name for name, obj in public_objects(module) if not (inspect.getdoc(obj) or "").strip()]


@pytest.mark.parametrize("name", public_modules())
def test_every_public_name_has_a_docstring(name):
    module = importlib.import_module(name)
    assert (module.__doc__ or "").strip(), f"{name} has no module docstring"
    assert undocumented(module) == []


def test_the_walk_covers_the_package_and_can_fail():
    modules = public_modules()
    assert {"reverb_twin.core.twin", "reverb_twin.core.radio.sensors", "reverb_twin.cli"} <= set(
        modules
    )
    fake = type(inspect)("fake_module")

    def bare():
        pass

    class Bare:
        def method(self):
            pass

    for obj in (bare, Bare):
        obj.__module__ = "fake_module"
    fake.bare, fake.Bare = bare, Bare
    assert undocumented(fake) == ["bare", "Bare", "Bare.method"]
