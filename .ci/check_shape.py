"""Size check (run by ``make check``): no class over ``MAX_CLASS_LINES`` code lines and no
function over ``MAX_FUNCTION_LINES`` unless its docstring says why (a line starting with
``Long because``). Code lines are the non-blank lines that are neither comments nor
docstrings, counted over the whole body (nested functions included).

Prints one line per violation and exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("planner", "daemon", "sim")
MAX_CLASS_LINES = 400
MAX_FUNCTION_LINES = 80
REASON = "Long because"


def _docstring_lines(tree: ast.AST) -> set[int]:
    """Lines of every docstring, and of attribute docstrings (a string after a statement)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        for statement in body:
            value = getattr(statement, "value", None)
            is_text = isinstance(value, ast.Constant) and isinstance(value.value, str)
            if is_text and isinstance(statement, ast.Expr):
                end = statement.end_lineno or statement.lineno
                lines.update(range(statement.lineno, end + 1))
    return lines


def code_lines(node: ast.AST, source: list[str], docs: set[int]) -> int:
    start, end = node.lineno, node.end_lineno or node.lineno  # type: ignore[attr-defined]
    count = 0
    for number in range(start, end + 1):
        text = source[number - 1].strip()
        if text and not text.startswith("#") and number not in docs:
            count += 1
    return count


def violations() -> list[str]:
    problems: list[str] = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text()
            tree = ast.parse(text, filename=str(path))
            source, docs = text.splitlines(), _docstring_lines(tree)
            rel = path.relative_to(ROOT).as_posix()
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef):
                    lines = code_lines(node, source, docs)
                    if lines > MAX_CLASS_LINES:
                        problems.append(
                            f"{rel}:{node.lineno}: class {node.name} has {lines} code lines"
                            f" (> {MAX_CLASS_LINES})"
                        )
                elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = code_lines(node, source, docs)
                    reason = REASON in (ast.get_docstring(node) or "")
                    if lines > MAX_FUNCTION_LINES and not reason:
                        problems.append(
                            f"{rel}:{node.lineno}: function {node.name} has {lines} code lines"
                            f" (> {MAX_FUNCTION_LINES}) and no '{REASON} ...' in its docstring"
                        )
    return problems


def main() -> int:
    problems = violations()
    for problem in problems:
        print(problem)
    if problems:
        print(f"shape: {len(problems)} violation(s)")
        return 1
    print("shape: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
