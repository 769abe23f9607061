"""Draw the package import graph from the code: ``docs/architecture-imports.png``.

The graph is the layering check's own (``.ci/check_layers.py``: every import, lazy ones
included, collapsed to packages). Packages are placed in rows by the longest import chain
below them (a package sits above everything it imports), ordered within a row by their
neighbours' positions; an arrow means "imports". ``make docs`` runs it; a test checks that
the picture and docs/architecture.md name every package there is.

Usage: ``python .ci/import_graph.py [OUT.png]``
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "architecture-imports.png"
FONT = cv2.FONT_HERSHEY_SIMPLEX
COLORS = {"planner": (150, 215, 150), "sim": (120, 190, 250), "daemon": (235, 200, 160)}
INK = (40, 40, 40)


def _checker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_layers", ROOT / ".ci" / "check_layers.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def package_edges() -> tuple[dict[str, set[str]], dict[str, list[str]]]:
    """Package -> the packages it imports (the layering check's graph), and package -> the
    names of its own modules."""
    checker = _checker()
    graph, _ = checker._graph()
    edges: dict[str, set[str]] = checker.package_graph(graph)
    modules: dict[str, list[str]] = {package: [] for package in edges}
    for module in graph:
        package = module if module in edges else module.rpartition(".")[0]
        if module != package:
            modules[package].append(module.rpartition(".")[2])
    return edges, {package: sorted(names) for package, names in modules.items()}


def layers(edges: dict[str, set[str]]) -> list[list[str]]:
    """Rows from the bottom: row k holds the packages whose longest import chain is k."""
    depth: dict[str, int] = {}

    def level(node: str, seen: tuple[str, ...] = ()) -> int:
        if node not in depth:
            below = [level(d, (*seen, node)) for d in edges.get(node, ()) if d not in seen]
            depth[node] = 1 + max(below, default=-1)
        return depth[node]

    for node in edges:
        level(node)
    rows: list[list[str]] = [[] for _ in range(max(depth.values()) + 1)]
    for node in sorted(depth):
        rows[depth[node]].append(node)
    return rows


def _order(rows: list[list[str]], edges: dict[str, set[str]]) -> list[list[str]]:
    """Sort each row by the mean position of what it imports (one sweep up from the bottom)."""
    position: dict[str, float] = {}
    ordered: list[list[str]] = []
    for row in rows:

        def key(node: str) -> tuple[float, str]:
            places = [position[d] for d in edges.get(node, ()) if d in position]
            return (sum(places) / len(places) if places else 0.5, node)

        row = sorted(row, key=key)
        for index, node in enumerate(row):
            position[node] = (index + 0.5) / len(row)
        ordered.append(row)
    return ordered


def _lines(names: list[str], width_chars: int = 34) -> list[str]:
    lines, line = [], ""
    for name in names:
        if line and len(line) + len(name) + 2 > width_chars:
            lines.append(line + ",")
            line = name
        else:
            line = f"{line}, {name}" if line else name
    return [*lines, line] if line else lines


def render(
    edges: dict[str, set[str]], modules: dict[str, list[str]], width: int = 1600
) -> np.ndarray:
    rows = _order(layers(edges), edges)
    texts = {node: _lines(modules.get(node, [])) for node in edges}
    box_height = 40 + 18 * max(len(lines) for lines in texts.values())
    row_height = box_height + 70
    height = 90 + row_height * len(rows)
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    title = "fare_patrol: package imports (an arrow means: imports), drawn from the code"
    cv2.putText(image, title, (20, 34), FONT, 0.7, INK, 2, cv2.LINE_AA)
    boxes: dict[str, tuple[int, int, int, int]] = {}
    for level, row in enumerate(rows):
        y = height - 40 - level * row_height - box_height
        for index, node in enumerate(row):
            widths = [cv2.getTextSize(node, FONT, 0.6, 2)[0][0]]
            widths += [cv2.getTextSize(line, FONT, 0.42, 1)[0][0] for line in texts[node]]
            half = max(widths) // 2 + 12
            cx = int(width * (index + 0.5) / len(row))
            boxes[node] = (cx - half, y, cx + half, y + box_height)
    for source in sorted(edges):
        x0, y0, x1, _ = boxes[source]
        for target in sorted(edges[source]):
            tx0, _, tx1, ty1 = boxes[target]
            start = ((x0 + x1) // 2, y0 + box_height)
            end = ((tx0 + tx1) // 2, ty1 - box_height)
            cv2.arrowedLine(image, start, end, (150, 150, 150), 1, cv2.LINE_AA, tipLength=0.02)
    for node, (x0, y0, x1, y1) in boxes.items():
        color = COLORS[node.split(".")[0]]
        cv2.rectangle(image, (x0, y0), (x1, y1), color, -1)
        cv2.rectangle(image, (x0, y0), (x1, y1), INK, 1)
        cv2.putText(image, node, (x0 + 12, y0 + 24), FONT, 0.6, INK, 2, cv2.LINE_AA)
        for number, line in enumerate(texts[node]):
            at = (x0 + 12, y0 + 44 + 18 * number)
            cv2.putText(image, line, at, FONT, 0.42, INK, 1, cv2.LINE_AA)
    return image


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else OUT
    if not cv2.imwrite(str(out), render(*package_edges())):
        print(f"import_graph: cannot write {out}", file=sys.stderr)
        return 1
    print(f"import_graph: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
