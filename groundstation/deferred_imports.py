"""numpy's submodules that `gs` never uses, loaded only when something touches them.

``import scipy.sparse`` (every plan that solves a QP: OSQP and PIQP take scipy's sparse
matrices) runs ``from numpy import *`` and then reads every public name of numpy (scipy's
``array_api_compat.numpy``), and numpy's ``__getattr__`` imports a submodule for each such name:
the Fortran wrapper generator ``numpy.f2py`` (which pulls in ``importlib.metadata`` and
``charset_normalizer``), ``numpy.testing`` (``unittest``), ``numpy.polynomial`` and
``numpy.ctypeslib``. Nothing in a `gs` process uses them, yet they were 0.08 s of the 0.16 s that
``import scipy.sparse`` took after numpy (docs/performance.md, "Fourth pass"). ``numpy.ma`` is
not deferred: numpy's own ``np.unique`` reads it.

``defer_unused_numpy_submodules`` puts a finder in front of ``sys.meta_path`` that gives these
modules the standard library's ``importlib.util.LazyLoader``: the import returns a module object
at once and runs the module's code on its first attribute access. So nothing changes for code
that does use them (the first attribute read gets the real module), only the time at which they
load. ``numpy.random`` is not deferred: the scenarios use it, and LazyLoader before
Python 3.12 is not safe for two threads touching a module first at once.

Only the ``gs`` entry point (``cli.main``) installs the finder: a program that imports
groundstation as a library keeps its import system as it was.
"""

from __future__ import annotations

import importlib.machinery
import sys
from collections.abc import Sequence
from types import ModuleType

#: numpy's submodules that scipy's import loads and nothing in `gs` uses.
DEFERRED = frozenset({"numpy.f2py", "numpy.testing", "numpy.polynomial", "numpy.ctypeslib"})


class _DeferredFinder:
    """A meta path finder (``importlib.abc.MetaPathFinder``'s protocol; not subclassed, as
    ``importlib.abc`` takes 0.01 s to import) that finds a module of ``DEFERRED`` as the path
    finder does, with its loader made lazy."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in DEFERRED:
            return None
        import importlib.util

        spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
        if spec is None or spec.loader is None:
            return None
        spec.loader = importlib.util.LazyLoader(spec.loader)
        return spec


def defer_unused_numpy_submodules() -> None:
    """Install the finder (once), at the start of a `gs` process: not where numpy is imported
    already (a program or a test calling ``cli.main``), whose imports stay as they were."""
    if "numpy" in sys.modules or any(isinstance(f, _DeferredFinder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _DeferredFinder())
