"""House rules that a scan can check: no function over 80 lines anywhere in the repository (the packages, the
scripts, the export templates and the tests; issue #42), and a README of at most 250 lines.

A function's length is from its ``def`` line to its last line (decorators not counted), nested functions
counted inside their parent as well as on their own. Files are the repository's tracked ``.py`` files
(``git ls-files``), or every ``.py`` file outside hidden and build folders where git is not at hand.
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT = 80
README_LINES = 250


def python_files(root: Path) -> list[Path]:
    """The repository's ``.py`` files."""
    try:
        listed = subprocess.run(["git", "ls-files", "*.py"], cwd=root, capture_output=True, text=True, check=True)
        files = [root / line for line in listed.stdout.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in root.rglob("*.py")
                 if not any(part.startswith(".") or part == "build" for part in p.relative_to(root).parts)]
    return [p for p in files if p.is_file()]


def long_functions(path: Path, root: Path = REPO, limit: int = LIMIT) -> list[tuple[str, int]]:
    """(``path:line name``, path relative to ``root``, and its lines) of each function in ``path`` longer than
    ``limit`` lines."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > limit:
                found.append((f"{path.relative_to(root)}:{node.lineno} {node.name}", length))
    return found


def test_the_scan_finds_a_method_one_line_over_and_not_one_at_the_limit(tmp_path):
    at_limit = "def f():\n" + "    x = 1\n" * (LIMIT - 2) + "    return x\n"
    over = "def g(self):\n" + "    x = 1\n" * (LIMIT - 1) + "    return x\n"
    method = "".join("    " + line + "\n" for line in over.splitlines())
    (tmp_path / "m.py").write_text(at_limit + "\n\nclass C:\n" + method)
    assert long_functions(tmp_path / "m.py", tmp_path) == [(f"m.py:{LIMIT + 4} g", LIMIT + 1)]


def test_no_function_in_the_repository_is_over_80_lines():
    files = python_files(REPO)
    folders = {p.relative_to(REPO).parts[0] for p in files}
    assert len(files) > 100 and {"scripts", "tests", "pacp_codec", "pipeline", "cli"} <= folders
    found = [item for path in files for item in long_functions(path)]
    assert found == [], "functions over 80 lines: " + ", ".join(f"{name} ({n})" for name, n in found)


def test_the_readme_is_short():
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert 50 < len(lines) <= README_LINES, f"README.md has {len(lines)} lines"
