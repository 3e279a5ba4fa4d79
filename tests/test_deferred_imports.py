"""The numpy submodules scipy's import would load are deferred in `gs` and still work on use."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from support.cli import REPO, gs_then_print

#: modules that only the deferred submodules' code imports
LOADED_BY_DEFERRED = "('numpy.f2py.crackfortran', 'numpy.testing._private.utils', 'unittest')"


def _python(code: str) -> str:
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip().splitlines()[-1]


def test_scipy_sparse_loads_the_unused_numpy_submodules_without_the_finder() -> None:
    code = f"import sys, scipy.sparse\nprint(sorted(m for m in {LOADED_BY_DEFERRED} if m in sys.modules))"
    assert _python(code) == str(sorted(eval(LOADED_BY_DEFERRED)))


def test_with_the_finder_they_load_only_when_touched_and_then_work() -> None:
    code = (
        "import sys\n"
        "from groundstation.deferred_imports import defer_unused_numpy_submodules\n"
        "defer_unused_numpy_submodules()\n"
        "import scipy.sparse\n"
        f"before = sorted(m for m in {LOADED_BY_DEFERRED} if m in sys.modules)\n"
        "import numpy.testing, numpy.polynomial\n"
        "numpy.testing.assert_allclose(numpy.polynomial.Polynomial([1.0, 2.0])(2.0), 5.0)\n"
        "print(before, 'unittest' in sys.modules, scipy.sparse.csc_matrix((2, 2)).nnz)"
    )
    assert _python(code) == "[] True 0"


def test_gs_plan_solves_its_qps_without_loading_them(tmp_path: Path) -> None:
    mission = REPO / "missions" / "exp1_perpendicular_3.yaml"  # three paths that cross: QPs
    out = tmp_path / "plan.mcap"
    probe = f"'piqp' in sys.modules or 'osqp' in sys.modules, [m for m in {LOADED_BY_DEFERRED} if m in sys.modules]"
    assert gs_then_print(["plan", mission, "-o", out], probe) == "True []"
    assert out.stat().st_size > 0
