"""The packages' layering: pacp_codec ← pacp_training, pacp_eval, pacp_optimizer ← pacp_pipeline ← pacp_cli.

Checked twice: statically, every import statement and ``importlib.import_module``
string in each package's source, wherever it stands (module level or inside a
function, so imports made at run time count too); and dynamically, importing
every module of a package in a fresh interpreter and listing what came in.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: package -> its folder in the repository (pyproject's package-dir)
FOLDERS = {"pacp_codec": "pacp_codec", "pacp_training": "training", "pacp_eval": "eval",
           "pacp_optimizer": "optimizer", "pacp_pipeline": "pipeline", "pacp_cli": "cli"}
#: package -> the project packages it may import. The pipeline runs the optimiser's allocations through the
#: codec and the classical codecs of the evaluation: it stands above them, and only the CLI imports it;
#: training, evaluation and the optimiser are peers.
ALLOWED = {
    "pacp_codec": set(),
    "pacp_training": {"pacp_codec"},
    "pacp_eval": {"pacp_codec"},
    "pacp_optimizer": {"pacp_codec"},
    "pacp_pipeline": {"pacp_codec", "pacp_eval", "pacp_optimizer"},
    "pacp_cli": {"pacp_codec", "pacp_training", "pacp_eval", "pacp_optimizer", "pacp_pipeline"},
}
PROJECT = set(FOLDERS) | {"pacp_configs", "pacp_samples"}


def imported_names(path: Path) -> set[str]:
    """Top-level names of the absolute imports in ``path``, and of string arguments to ``import_module``."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            names.add(node.args[0].value.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FOLDERS))
def test_no_package_imports_one_above_it_anywhere_in_its_source(package):
    wrong = {}
    for path in sorted((REPO / FOLDERS[package]).rglob("*.py")):
        bad = (imported_names(path) & PROJECT) - ALLOWED[package] - {package, "pacp_configs", "pacp_samples"}
        if bad:
            wrong[str(path.relative_to(REPO))] = sorted(bad)
    assert wrong == {}


def test_the_command_table_names_only_modules_of_the_cli():
    from pacp_cli.main import COMMANDS

    for name in COMMANDS:
        assert (REPO / "cli" / "commands" / f"{name.replace('-', '_')}.py").is_file(), name


@pytest.mark.slow
@pytest.mark.parametrize("package", ["pacp_codec", "pacp_training", "pacp_eval", "pacp_optimizer", "pacp_pipeline"])
def test_importing_every_module_of_a_package_loads_nothing_above_it(package):
    code = (
        "import importlib, json, pkgutil, sys, warnings\n"
        "warnings.simplefilter('ignore')\n"
        f"pkg = importlib.import_module({package!r})\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(json.dumps(sorted({n.split('.')[0] for n in sys.modules})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO).stdout
    loaded = set(json.loads(out.splitlines()[-1])) & set(FOLDERS)
    assert loaded - ALLOWED[package] - {package} == set()
    if package in ("pacp_codec", "pacp_optimizer"):
        assert "pacp_cli" not in loaded


def test_the_optimiser_and_the_lambda_table_never_import_torch():
    code = (
        "import importlib, pkgutil, sys\n"
        "import pacp_codec.lambda_table, pacp_optimizer\n"
        "for m in pkgutil.walk_packages(pacp_optimizer.__path__, 'pacp_optimizer.'):\n"
        "    importlib.import_module(m.name)\n"
        "assert 'torch' not in sys.modules and 'pacp_codec.codec' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, capture_output=True)
