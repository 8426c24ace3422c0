"""The package's layers (issue 20): no import circles, each layer importing only those below it (the
order of pyproject.toml's import-linter contract), and a core that runs on numpy and scipy alone."""

from __future__ import annotations

import copy
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("mujoco", "pinocchio", "rerun", "matplotlib", "pyarrow", "pandas", "toppra", "ruckig")


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("atls", cache_dir=None)


def _cycles(graph: grimp.ImportGraph) -> list[tuple[str, ...]]:
    """Every import circle through a module of atls, as the chain from a module back to itself."""
    found = []
    for module in sorted(graph.modules):
        for imported in sorted(graph.find_modules_directly_imported_by(module)):
            back = graph.find_shortest_chain(importer=imported, imported=module)
            if back is not None:
                found.append((module, *back))
    return found


def test_no_import_circles(graph):
    assert _cycles(graph) == []


def test_a_circle_is_found(graph):
    # the check above would pass on a graph it cannot read: a circle added here must be found
    circled = copy.deepcopy(graph)
    circled.add_import(importer="atls.core.paths", imported="atls.experiment.config")
    assert ("atls.core.paths", "atls.experiment.config", "atls.core.paths") in _cycles(circled)


def _layers() -> list[grimp.Layer]:
    contract = next(c for c in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
                    if c["type"] == "layers")
    return [grimp.Layer(*(m.strip() for m in layer.split(":")), independent=False) for layer in contract["layers"]]


def test_layers_import_only_those_below(graph):
    layers = _layers()
    assert [layer.module_tails for layer in layers][-4:] == [{"atls.experiment"}, {"atls.scalers"}, {"atls.sim"},
                                                             {"atls.core"}]
    illegal = graph.find_illegal_dependencies_for_layers(layers=layers)
    assert sorted(f"{d.importer} -> {d.imported}" for d in illegal) == []


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60,
                          cwd=ROOT)


def test_core_runs_without_the_simulators():
    """``import atls.core``, then the filter closing the loop with the KBE on a two-joint point mass
    (``H = diag(2, 3)``, no gravity or friction) written in numpy: the bounds are the closed form and
    the filter reaches the reference within them (to 2e-5: xdot >= 0 keeps the step past it that a bound
    change between two samples caused)."""
    done = _python(f"""
        import sys
        import numpy as np
        import atls.core
        from atls.core.bounds import KBE
        from atls.core.dynamics import Limits
        from atls.core.filter import ATLSFilter
        from atls.core.paths import Ellipse

        class PointMass:
            H = np.array([2.0, 3.0])
            def tau(self, q, v, a):
                return self.H * a
            def inertia_times(self, q, a):
                return self.H * a

        path = Ellipse([0.0, 0.0], [1.0, 0.0], [0.0, 1.0], 0.0, 1.0)
        limits = Limits(np.array([-6.0, -6.0]), np.array([6.0, 6.0]), np.array([-1.5, -1.5]), np.array([1.5, 1.5]))
        kbe = KBE(PointMass(), path, limits, np.zeros(2), np.zeros(2))
        g = np.zeros((3, 2))
        first = kbe.evaluate(0.0, 0.0, np.array([1.0, 0.0]), np.zeros(2))
        f = ATLSFilter(0.01)
        worst = 0.0
        for k in range(400):
            x, xdot = f.state
            path.evaluate(x, g)
            b = kbe.evaluate(x, xdot, g[0].copy(), g[1] * xdot)
            s = f.step(1.0, 0.0, b)
            tau = PointMass.H * (g[1] * s.xddot + g[2] * xdot * xdot)
            worst = max(worst, float(np.max(np.abs(tau))) / 6.0, s.xdot / b.v_max)
        print(tuple(first), round(f.state[0], 4), f.state[1], worst <= 1.0 + 1e-9)
        print(sorted(m for m in {HEAVY!r} if m in sys.modules))
        """)
    assert done.returncode == 0, done.stderr
    bounds, heavy = done.stdout.splitlines()
    assert bounds == "(-2.0, 2.0, 0.0, 1.5) 1.0 0.0 True"
    assert heavy == "[]"


def test_old_module_paths_are_the_new_modules():
    done = _python("""
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import atls.filter
            from atls import paths
        import atls.core.filter, atls.core.paths
        print(atls.filter is atls.core.filter, paths is atls.core.paths, atls.filter.__spec__.name)
        print([str(w.message) for w in caught if w.category is DeprecationWarning])
        """)
    assert done.returncode == 0, done.stderr
    same, warned = done.stdout.splitlines()
    assert same == "True True atls.core.filter"
    assert warned == ("['atls.filter is deprecated: import atls.core.filter', "
                      "'atls.paths is deprecated: import atls.core.paths']")
