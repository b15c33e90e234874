"""Size figures of the package, for reviews and issue notes: the largest modules, functions longer
than 80 lines and functions taking more than 7 parameters (``self`` not counted).

    .venv/bin/python .ci/code_metrics.py [ROOT]   # ROOT: the package folder (default pipeline/)
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

LONG_FUNCTION = 80
MANY_PARAMETERS = 7


def main(root: Path) -> None:
    modules = []
    long, wide = [], []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        modules.append((len(text.splitlines()), path))
        for node in ast.walk(ast.parse(text)):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            where = f"{path}:{node.lineno} {node.name}"
            lines = node.end_lineno - node.lineno + 1
            if lines > LONG_FUNCTION:
                long.append((lines, where))
            arguments = node.args
            names = [a.arg for a in arguments.posonlyargs + arguments.args + arguments.kwonlyargs]
            count = len([n for n in names if n not in ("self", "cls")]) + bool(arguments.vararg) + bool(arguments.kwarg)
            if count > MANY_PARAMETERS:
                wide.append((count, where))
    modules.sort(reverse=True)
    print(f"modules: {len(modules)}, lines: {sum(n for n, _ in modules)}")
    print("largest modules:")
    for lines, path in modules[:8]:
        print(f"  {lines:5d}  {path}")
    print(f"functions over {LONG_FUNCTION} lines: {len(long)}")
    for lines, where in sorted(long, reverse=True):
        print(f"  {lines:5d}  {where}")
    print(f"functions over {MANY_PARAMETERS} parameters: {len(wide)}")
    for count, where in sorted(wide, reverse=True):
        print(f"  {count:5d}  {where}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "pipeline")
