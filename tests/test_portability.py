"""The same seed gives the same episode on every CPU: nothing on an episode's path may ask the
machine for a result whose last bits it chooses.

The C library's transcendental functions (glibc has one variant for CPUs with FMA and
one without), NumPy's on arrays (its own SIMD code on AVX-512 machines), BLAS and LAPACK
(kernels per CPU) and CPython's ``x ** y`` (the C library's pow) all round differently
from one machine to the next, and a swing-up is chaotic. So the modules that compute an
episode (the model, the simulator, the envs, the policies, the evaluation, the plugins'
controllers) use :mod:`rip_gym.model.elementary` and :mod:`rip_gym.model.linalg`
instead, and this test reads their source for the forbidden calls. A line that needs one
anyway says why in a ``# portable: ...`` comment on it or just above it. ``.ci/run``
then runs the tests that pin episodes again with the CPU's features switched off.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
ON_THE_PATH = ["rip_gym/model", "rip_gym/sim", "rip_gym/envs", "rip_gym/estimation", "rip_gym/policies",
               "rip_gym/evaluation", "rip_gym/identification", "nmpc", "ilc"]  # fmt: skip
# Not on an episode's path: drawing, and the elementary functions' own fallback.
LEFT_OUT = {"rip_gym/model/elementary.py"}
LEFT_OUT_FOLDERS = ("rip_gym/envs/render/",)
# Identification fits by least squares through LAPACK (SciPy's filters and least_squares):
# its parameters agree across CPUs only to the fit's tolerance (docs/environment.md, "Guarantees").
ROUNDED = {"rip_gym/identification/fit.py", "rip_gym/identification/regressor.py"}

MACHINE_ROUNDED = {
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "asin", "acos", "atan", "atan2", "sinh",
    "cosh", "tanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "power", "float_power", "pow",
    "hypot", "dot", "vdot", "inner", "matmul", "einsum", "tensordot", "linalg", "special",
}  # fmt: skip
LIBRARIES = {"np", "numpy", "math", "scipy"}
MODULES = ("math", "numpy", "scipy.linalg", "scipy.special")
pytestmark = pytest.mark.pins  # cheap, and it says why a pin moved


def path_modules() -> list[str]:
    files = sorted(p.relative_to(ROOT).as_posix() for f in ON_THE_PATH for p in (ROOT / f).rglob("*.py"))
    return [f for f in files if f not in LEFT_OUT | ROUNDED and not f.startswith(LEFT_OUT_FOLDERS)]


def _compiled(node: ast.AST) -> bool:
    return isinstance(node, ast.FunctionDef) and any("jit" in ast.unparse(d) for d in node.decorator_list)


def _exact_power(node: ast.BinOp) -> bool:
    """2.0 ** n with a constant n is a power of two, exact in every C library."""
    return isinstance(node.left, ast.Constant) and node.left.value in (2, 2.0) and isinstance(
        node.right, (ast.Constant, ast.UnaryOp)
    )


def machine_rounded_calls(source: str) -> list[tuple[int, str]]:
    """(line, code) of each call whose last bits the machine chooses, outside ``# portable:`` lines."""
    tree = ast.parse(source)
    lines = source.splitlines()
    compiled = {id(n) for f in ast.walk(tree) if _compiled(f) for n in ast.walk(f)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in MACHINE_ROUNDED:
            root = node.value
            if isinstance(root, ast.Name) and root.id in LIBRARIES:
                found.append((node.lineno, ast.unparse(node)))
            elif isinstance(root, ast.Attribute) and root.attr == "linalg":
                found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and id(node) not in compiled:
            # numba compiles x ** 2 into x * x; CPython calls pow
            if not _exact_power(node):
                found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.ImportFrom) and node.module in MODULES:
            names = [a.name for a in node.names if a.name in MACHINE_ROUNDED]
            found += [(node.lineno, f"from {node.module} import {name}") for name in names]
    marked = {n for n, line in enumerate(lines, 1) if "# portable:" in line + (lines[n - 2] if n > 1 else "")}
    return [(n, code) for n, code in found if n not in marked]


def test_the_scan_finds_what_it_forbids():
    source = (
        "import math\nimport numpy as np\n"
        "a = np.sin(x)\nb = math.exp(y)\nc = A @ B\nd = np.linalg.solve(A, b)\ne = y ** 2\nf = 2.0 ** -10\n"
        "g = np.cos(z)  # portable: for a plot\n"
        "@numba.njit\ndef k(x):\n    return x ** 2\n"
    )
    assert sorted(n for n, _ in machine_rounded_calls(source)) == [3, 4, 5, 6, 7]


@pytest.mark.parametrize("module", path_modules())
def test_no_module_on_an_episode_s_path_asks_the_machine_for_its_last_bits(module):
    found = machine_rounded_calls((ROOT / module).read_text())
    assert not found, f"{module}: " + "; ".join(f"line {n}: {code}" for n, code in found) + (
        " — use rip_gym.model.elementary / rip_gym.model.linalg, or say '# portable: why' on the line"
    )

