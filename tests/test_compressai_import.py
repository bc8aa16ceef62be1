"""pacp_codec.compressai_import: CompressAI's coding modules without compressai/__init__.py, to the same bytes."""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from pacp_codec.compressai_import import SUPPORTED_VERSION

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "dashcam_000.png"
#: What compressai/__init__.py (1.2.8) defines besides its imports, and the stand-in provides.
INIT_NAMES = {"_entropy_coder", "_available_entropy_coders", "set_entropy_coder", "get_entropy_coder",
              "available_entropy_coders", "__all__"}
#: Modules that only CompressAI's package __init__ (or the full scipy.stats) brings in.
HEAVY = ["torch_geometric", "torchvision", "compressai.models", "compressai.datasets", "compressai.registry",
         "scipy.stats._stats_py", "matplotlib", "torch._dynamo"]

CODE_CODE = """
import hashlib, json, sys
if sys.argv[1] == "plain":
    import compressai  # its own __init__.py, before pacp_codec
from pacp_codec import compressai_import
import compressai
from pacp_codec.codec import Codec
from pacp_codec.image import load_image
codec = Codec.from_checkpoint(precision="fp32")
data = codec.compress(load_image(sys.argv[2]), 0.01)
image = codec.decompress(data)
print(json.dumps({"deferred": compressai_import.DEFERRED, "data": data.hex(),
                  "image": hashlib.sha256(image.tobytes()).hexdigest(), "coder": compressai.get_entropy_coder(),
                  "coders": compressai.available_entropy_coders(), "geometric": "torch_geometric" in sys.modules}))
"""


def run_python(code: str, *args) -> str:
    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]


#: compressai/version.py, read without importing compressai
VERSION_FILE = Path(importlib.util.find_spec("compressai").origin).with_name("version.py")
supported = pytest.mark.skipif(
    f'__version__ = "{SUPPORTED_VERSION}"' not in VERSION_FILE.read_text(),
    reason=f"CompressAI {SUPPORTED_VERSION} is not installed: pacp_codec imports it the usual way",
)


@pytest.mark.slow
@supported
def test_the_codec_writes_and_decodes_the_same_bytes_either_way():
    deferred = json.loads(run_python(CODE_CODE, "deferred", SAMPLE))
    plain = json.loads(run_python(CODE_CODE, "plain", SAMPLE))
    assert deferred["deferred"] and not deferred["geometric"]
    assert not plain["deferred"] and plain["geometric"]  # the package's own __init__ ran
    for key in ("data", "image", "coder", "coders"):
        assert deferred[key] == plain[key], key


@pytest.mark.slow
@supported
def test_pacp_encode_and_decode_load_neither_torch_geometric_nor_the_rest_of_compressai(tmp_path):
    code = f"""
import json, sys
from pacp_cli.main import main
assert main(["encode", {str(SAMPLE)!r}, {str(tmp_path / "a.pacp")!r}, "--lmbda", "0.01"]) == 0
assert main(["decode", {str(tmp_path / "a.pacp")!r}, {str(tmp_path / "a.png")!r}]) == 0
heavy = [m for m in {HEAVY!r} if m in sys.modules]
import compressai, scipy.stats
lazy = ["scipy.stats._stats_py" in sys.modules, float(scipy.stats.norm.ppf(0.5)), "scipy.stats._stats_py" in sys.modules]
try:
    compressai.no_such_module
    missing = None
except AttributeError as exc:
    missing = str(exc)
print(json.dumps({{"heavy": heavy, "lazy": lazy, "version": compressai.__version__, "typing": compressai.typing.__name__,
                  "missing": missing}}))
"""
    out = json.loads(run_python(code))
    assert out["heavy"] == []
    assert out["lazy"] == [False, 0.0, True]  # scipy.stats loads on first use
    assert out["version"] == SUPPORTED_VERSION
    assert out["typing"] == "compressai.typing"  # other subpackages: imported on first access
    assert "no attribute 'no_such_module'" in out["missing"]


@pytest.mark.slow
@supported
def test_another_compressai_version_is_imported_the_usual_way():
    code = """
import sys
from pacp_codec import compressai_import
del sys.modules["compressai"], sys.modules["compressai.version"]
compressai_import.SUPPORTED_VERSION = "0.0"
assert compressai_import._install() is False and "compressai" not in sys.modules
import compressai.entropy_models
print("compressai.datasets" in sys.modules)
"""
    assert run_python(code) == "True"


@supported
def test_compressai_init_defines_only_what_the_stand_in_provides():
    """The reading of compressai/__init__.py that the module docstring relies on, checked on the file itself."""
    origin = VERSION_FILE.with_name("__init__.py")
    defined, submodules = set(), set()
    statements = list(ast.parse(origin.read_text()).body)
    while statements:
        node = statements.pop()
        if isinstance(node, ast.Try):
            statements += node.body + [s for h in node.handlers for s in h.body]
        elif isinstance(node, ast.FunctionDef):
            defined.add(node.name)
        elif isinstance(node, ast.Assign):
            defined |= {t.id for t in node.targets}
        elif isinstance(node, ast.ImportFrom) and node.module == "compressai":
            submodules |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.level, node.module) == (1, "version"):
            assert [a.name for a in node.names] == ["__version__"]
        elif isinstance(node, ast.Import):
            assert [a.name for a in node.names] == ["range_coder"]
        elif not isinstance(node, (ast.Pass, ast.Expr)):
            raise AssertionError(f"unexpected statement at line {node.lineno} of {origin}")
    assert defined == INIT_NAMES
    package = origin.parent
    assert all((package / name / "__init__.py").is_file() or (package / f"{name}.py").is_file() for name in submodules)
