"""The package's layers (``[tool.importlinter]`` in pyproject.toml), enforced.

``lint-imports`` checks the contracts: which layer may import which, no cycles, control and
learning free of what they should not need. It sees imports inside functions too, so a
function-local import cannot hide a back edge; the AST test below also keeps such imports
of the package's own modules to the few that have a reason (start-up time, heavy optional
dependencies), listed with it.
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "drake_hiergrasp"

LOCAL_IMPORTS_ALLOWED = {
    ("drake_hiergrasp.cli", "*"): "start-up time: `hiergrasp --help` and each command load "
    "only what they use (torch, Drake and open3d take seconds to import)",
    ("drake_hiergrasp.experiments", "*"): "start-up time, as for the command line: each "
    "experiment's --help and the job runner's workers load only what they use",
    ("drake_hiergrasp.dataset.generate", "drake_hiergrasp.perception.segmentation"): "open3d "
    "(its RANSAC) is loaded only when a record's perceivability is checked",
}
"""(importer, imported) → why the import is inside a function. An importer names a module
or a package (its modules too); '*' allows any of the package's modules."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _local_imports(path: Path) -> list[tuple[str, int]]:
    """(imported module, line) of every import of the package inside a function."""
    module = _module_name(path)
    found = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if in_function and isinstance(child, ast.ImportFrom):
                name = child.module or ""
                if child.level:  # relative: resolve against the importer's package
                    base = module.split(".")[: -child.level]
                    name = ".".join([*base, name]) if name else ".".join(base)
                if name.split(".")[0] == "drake_hiergrasp":
                    found.append((name, child.lineno))
            elif in_function and isinstance(child, ast.Import):
                found.extend(
                    (a.name, child.lineno)
                    for a in child.names
                    if a.name.split(".")[0] == "drake_hiergrasp"
                )
            visit(child, inner)

    visit(ast.parse(path.read_text()), False)
    return found


def _allowed(importer: str, imported: str) -> bool:
    for (who, what), _reason in LOCAL_IMPORTS_ALLOWED.items():
        if importer == who or importer.startswith(who + "."):
            if what == "*" or imported == what:
                return True
    return False


def test_layer_contract_is_kept():
    """``lint-imports`` with the project's contracts (what CI runs)."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    run = subprocess.run(
        [
            sys.executable,
            "-c",
            "from importlinter.cli import lint_imports_command as c; c()",
            "--no-cache",
            "--no-logo",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout and "BROKEN" not in run.stdout


def test_no_function_local_imports_of_the_package_without_a_reason():
    offending, used = [], set()
    for path in sorted(PACKAGE.rglob("*.py")):
        importer = _module_name(path)
        for imported, line in _local_imports(path):
            if _allowed(importer, imported):
                used |= {
                    key
                    for key in LOCAL_IMPORTS_ALLOWED
                    if (importer == key[0] or importer.startswith(key[0] + "."))
                    and key[1] in ("*", imported)
                }
            else:
                offending.append(f"{path.relative_to(ROOT)}:{line} imports {imported}")
    assert not offending, (
        "imports of the package inside functions (move them to the top of the module; if one "
        "would make a cycle, the modules are in the wrong layers; if it is for start-up time "
        "or a heavy optional dependency, add it to LOCAL_IMPORTS_ALLOWED with the reason):\n"
        + "\n".join(offending)
    )
    existing = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    stale = [
        k
        for k in LOCAL_IMPORTS_ALLOWED
        if k not in used and any(m == k[0] or m.startswith(k[0] + ".") for m in existing)
    ]
    assert not stale, f"allowed local imports that no longer exist: {stale}"


def test_error_types_are_defined_in_errors_py():
    """Every exception class of the package lives in ``drake_hiergrasp/errors.py`` (other
    modules may re-export them)."""
    elsewhere = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "errors.py" and path.parent == PACKAGE:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = [ast.unparse(b).split(".")[-1] for b in node.bases]
                if any(b.endswith(("Error", "Exception")) for b in bases):
                    elsewhere.append(f"{path.relative_to(ROOT)}:{node.lineno} class {node.name}")
    assert not elsewhere, "define error types in drake_hiergrasp/errors.py:\n" + "\n".join(
        elsewhere
    )


def test_learning_and_prediction_load_no_drake_systems():
    """The frame type needs only numpy and pydrake.math: learning from a dataset and
    predicting do not import Drake's systems framework (nor the multibody plant)."""
    code = (
        "import sys\n"
        "import drake_hiergrasp.features.learning, drake_hiergrasp.features.prediction\n"
        "import drake_hiergrasp.features.model_io, drake_hiergrasp.dataset.store\n"
        "loaded = sorted(m for m in sys.modules if m.startswith(('pydrake.systems', "
        "'pydrake.multibody')))\n"
        "print(loaded)\n"
        "assert not loaded\n"
    )
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
