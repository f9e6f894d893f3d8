"""A meta-path finder that refuses to import one package (and its submodules), with a message.

Used where cosim keeps a module that a library would import out of its own start-up: the runner
defers scipy.linalg while numba loads cosim's kernels (cosim.runner), and the `cosim` command keeps
the coverage package out of numba's import (cosim.cli.entry).  No import-time side effect: a
finder does nothing until it is put on ``sys.meta_path``.
"""

from __future__ import annotations


class RefuseImport:
    """``sys.meta_path.insert(0, RefuseImport("scipy.linalg", "why"))``: importing the package or
    any of its submodules raises ModuleNotFoundError("<name> <why>")."""

    def __init__(self, package: str, why: str):
        self.package, self.why = package, why

    def find_spec(self, name, path=None, target=None):
        if name == self.package or name.startswith(self.package + "."):
            raise ModuleNotFoundError(f"{name} {self.why}", name=name)
        return None


__all__ = ["RefuseImport"]
