"""Where a results file came from, and whether the code it measured has changed since.

A results file records the commit it ran at and a *fingerprint* of the code it measured:
for each of the package's modules loaded in the process that wrote it, a hash of the
module's syntax tree without docstrings. Reformatting a file, or editing a comment or a
docstring, leaves the fingerprint as it was; any change to what the code does changes it.
``stale_results`` compares a results folder's fingerprints with the code as it is now, so a
test can fail when a committed result is older than the code it measures.
"""

from __future__ import annotations

import ast
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "drake_hiergrasp"
ROOT = Path(__file__).resolve().parent


def _without_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return tree


def source_fingerprint(source: str) -> str:
    """A short hash of what ``source`` does: its syntax tree without docstrings, comments,
    formatting or line numbers."""
    tree = _without_docstrings(ast.parse(source))
    return hashlib.sha256(ast.dump(tree).encode()).hexdigest()[:16]


def module_file(name: str) -> Path | None:
    """The source file of the package's module ``name`` (found without importing it), or
    None where there is none."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = ROOT.joinpath(*parts[1:])
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imported(name: str, path: Path) -> set[str]:
    """The package's modules that module ``name`` imports anywhere (inside functions too),
    with the packages above them (whose ``__init__`` runs first)."""
    found = set()
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative to the importer's package
                parts = name.split(".")[: len(name.split(".")) - node.level + is_package]
                base = ".".join([*parts, base] if base else parts)
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for target in targets:
            parts = target.split(".")
            if parts[0] == PACKAGE:
                found.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return {m for m in found if module_file(m) is not None}


def code_of(*modules: str) -> dict[str, str]:
    """{module: fingerprint} for ``modules`` and every module of the package they import,
    directly or not (found in the source, so imports inside functions and in worker
    processes count): the code a result computed by them depends on."""
    todo, seen = [m for m in modules if module_file(m) is not None], {}
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = module_file(name)
        seen[name] = source_fingerprint(path.read_text())
        todo.extend(_imported(name, path) - seen.keys())
    return dict(sorted(seen.items()))


def loaded_code() -> dict[str, str]:
    """``code_of`` every module of the package loaded in this process."""
    return code_of(*(n for n in sys.modules if n == PACKAGE or n.startswith(PACKAGE + ".")))


@dataclass(frozen=True)
class StaleResult:
    """A results file whose code has changed since it was written."""

    path: Path
    changed: tuple[str, ...]
    """Modules whose code differs now (or that no longer exist)."""
    command: str
    """The command that regenerates the file (from the file itself)."""

    def __str__(self) -> str:
        return (
            f"{self.path.name} is older than the code it measures "
            f"({', '.join(self.changed)} changed since it was written); "
            f"regenerate it: {self.command or 'see its header'}"
        )


def stale_results(folder: Path) -> list[StaleResult]:
    """The JSON results files in ``folder`` that record a code fingerprint (``"code"``) no
    longer matching the package's modules as they are now."""
    stale = []
    for path in sorted(Path(folder).glob("*.json")):
        try:
            result = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        code = result.get("code") if isinstance(result, dict) else None
        if not isinstance(code, dict):
            continue
        changed = []
        for name, fingerprint in code.items():
            now = module_file(name)
            if now is None or source_fingerprint(now.read_text()) != fingerprint:
                changed.append(name)
        if changed:
            stale.append(StaleResult(path, tuple(changed), str(result.get("command", ""))))
    return stale
