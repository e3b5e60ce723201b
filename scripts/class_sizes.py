"""List the classes longer than a threshold, longest first (issue 9: "no class over about
150 lines in companion/ or sitl/ without a stated reason").

    python scripts/class_sizes.py [--min-lines N] [PATH ...]    (default: 120, companion sitl)

A class's length runs from its first decorator (or ``class`` line) to its last line,
docstrings and blank lines included, as a reader meets it. Nested classes are listed
on their own as well as inside their parent.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path


def class_sizes(paths: list[Path]) -> list[tuple[int, str, str]]:
    """(lines, name, file:line) of every class in the .py files under ``paths``."""
    rows = []
    for root in paths:
        for path in sorted(root.rglob("*.py")) if root.is_dir() else [root]:
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.ClassDef) and node.end_lineno is not None:
                    start = min([node.lineno, *(d.lineno for d in node.decorator_list)])
                    rows.append((node.end_lineno - start + 1, node.name, f"{path}:{node.lineno}"))
    return sorted(rows, key=lambda r: (-r[0], r[2]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--min-lines", type=int, default=120, help="list classes at least this long")
    parser.add_argument("paths", nargs="*", type=Path, default=[Path("companion"), Path("sitl")])
    args = parser.parse_args()
    for lines, name, where in class_sizes(args.paths):
        if lines >= args.min_lines:
            print(f"{lines:5d}  {name:28s} {where}")


if __name__ == "__main__":
    main()
