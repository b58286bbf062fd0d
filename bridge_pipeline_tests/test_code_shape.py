"""The shape the code keeps: no function longer than a screenful and a half."""

from __future__ import annotations

import ast
from pathlib import Path

import bridge_pipeline

MAX_FUNCTION_LINES = 120


def test_no_function_is_longer_than_120_lines():
    package = Path(bridge_pipeline.__file__).parent
    long = []
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(package)}:{node.lineno} {node.name} ({n})")
    assert long == [], "split these along their phases: " + ", ".join(long)
