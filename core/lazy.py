"""Lazy re-exports and moved modules: a package's public names stay where users import them.

`trajcheck --help` and light commands must start fast, so a package `__init__` maps each public
name to the submodule that defines it and imports that module on first use (PEP 562). When a
module moves, `alias_moved_modules` keeps its old dotted path importable as the same module
object (`import trajcheck.eval.detector` gives `trajcheck.eval.detect.estimator`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from collections.abc import Callable, Mapping
from types import CodeType, ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from importlib.machinery import ModuleSpec

__all__ = ["alias_moved_modules", "lazy_exports"]


def _absolute(package: str, module: str) -> str:
    return module if module.startswith("trajcheck.") else f"{package}.{module}"


def lazy_exports(package: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module `__getattr__` for `package`: `names` maps public name -> module.

    A module is relative to `package` (`"detect.scoring"`) or absolute (`"trajcheck.core.x"`).
    """

    def __getattr__(name: str) -> Any:  # noqa: N807 (the module hook's name is fixed)
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(_absolute(package, module)), name)

    return __getattr__


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports `<package>.<old>` as the module now at its new path (one module object)."""

    def __init__(self, package: str, moved: Mapping[str, str]) -> None:
        self.package = package
        self.moved = dict(moved)

    def find_spec(self, fullname: str, path: object, target: object = None) -> ModuleSpec | None:
        package, _, name = fullname.rpartition(".")
        if package != self.package or name not in self.moved:
            return None
        new = importlib.util.find_spec(_absolute(self.package, self.moved[name]))
        return importlib.util.spec_from_loader(fullname, self, origin=new.origin if new else None)

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        name = spec.name.rpartition(".")[2]
        return importlib.import_module(_absolute(self.package, self.moved[name]))

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module was imported under its new name."""

    def get_code(self, fullname: str) -> CodeType | None:
        """The new module's code, so that `python -m <old path>` runs it (runpy asks for it)."""
        name = fullname.rpartition(".")[2]
        spec = importlib.util.find_spec(_absolute(self.package, self.moved[name]))
        loader = spec.loader if spec else None
        return (
            loader.get_code(spec.name) if isinstance(loader, importlib.abc.InspectLoader) else None
        )


def alias_moved_modules(package: str, moved: Mapping[str, str]) -> None:
    """Make `<package>.<old>` import the module at `moved[old]` (relative or absolute)."""
    if not any(getattr(f, "package", None) == package for f in sys.meta_path):
        sys.meta_path.append(_MovedModules(package, moved))
