"""A meta-path finder that refuses to import one package (and its submodules), with a message.

Used where cosim keeps a module that a library would import out of its own start-up: the runner
defers scipy.linalg while numba loads cosim's kernels (cosim.prewarm), and the `cosim` command keeps
out of numba's import the coverage package, PyYAML where numba would only look for a config file
that is not there, and SciPy (numba's version check of it), and cloudpickle out of pyarrow.lib's
(cosim.cli.entry).  No import-time side effect: a
finder does nothing until it is put on ``sys.meta_path``.
"""

from __future__ import annotations


class RefuseImport:
    """``sys.meta_path.insert(0, RefuseImport("scipy.linalg", "why"))``: importing the package or
    any of its submodules raises ModuleNotFoundError("<name> <why>").

    With `during` (a module name), only while that module's own import runs (its code executing:
    it is in sys.modules with its spec still initialising), so that the one importer that would
    load the package without needing it goes without, and everything after may import it."""

    def __init__(self, package: str, why: str, during: str | None = None):
        self.package, self.why, self.during = package, why, during

    def find_spec(self, name, path=None, target=None):
        if name == self.package or name.startswith(self.package + "."):
            if self.during is not None:
                import sys

                importer = sys.modules.get(self.during)
                spec = getattr(importer, "__spec__", None)
                if not getattr(spec, "_initializing", False):
                    return None
            raise ModuleNotFoundError(f"{name} {self.why}", name=name)
        return None


__all__ = ["RefuseImport"]
