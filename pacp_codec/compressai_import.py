"""CompressAI's coding modules without its package ``__init__``: imported before any ``compressai`` import.

``import compressai`` (1.2.8) runs ``compressai/__init__.py``, which imports
every subpackage - ``datasets``, ``latent_codecs``, ``models`` (with the
point-cloud models), ``registry``, ``transforms``, ``zoo`` ... - and through
``compressai.registry.transforms`` torchvision and torch_geometric (which loads
torch._dynamo, sympy and pandas): some 2,700 modules and several seconds on top
of torch itself. pacp_codec uses only these parts of CompressAI, which import
no subpackage of it but ``compressai.ops``:

* ``compressai.entropy_models`` (``EntropyBottleneck``): numpy, scipy.stats,
  torch, ``compressai.ops`` and the C++ extension ``compressai._CXX``; when an
  entropy model is built, ``compressai.ans`` (the C++ rANS coder) and the
  functions ``get_entropy_coder`` and ``available_entropy_coders`` of
  ``compressai/__init__.py``;
* ``compressai.layers`` (``GDN``): torch and ``compressai.ops``;
* ``compressai.ops`` (``quantize_ste``, ``LowerBound``,
  ``NonNegativeParametrizer``): torch.

(``compressai.models`` is not usable so: its ``__init__`` imports the
point-cloud models, and ``models.base`` imports ``latent_codecs``, whose
``__init__`` imports ``registry``. The model therefore derives from
``nn.Module`` and :mod:`pacp_codec.layers` has its own ``conv``/``deconv``.)

Importing this module, when ``compressai`` is not imported yet and
``compressai/version.py`` says :data:`SUPPORTED_VERSION`, puts into
``sys.modules["compressai"]`` the package module that the import system makes
from ``compressai``'s own spec (its ``__path__``, ``__file__``, ``__spec__``)
without executing ``__init__.py``, so importing a submodule runs only that
submodule's code. In place of ``__init__.py`` the package gets what it defines
besides its imports: ``__version__``, and :func:`get_entropy_coder`,
:func:`set_entropy_coder` and :func:`available_entropy_coders` with 1.2.8's
behaviour (``"ans"`` by default; ``"rangecoder"`` as well when the
``range_coder`` module is installed). Any other attribute of the package
(``compressai.zoo``, ``compressai.datasets`` ...) is its submodule of that
name, imported on first use (a module ``__getattr__``, PEP 562), so code that
uses ``compressai`` as usual still works and loads what it touches.

scipy.stats (about a second) is imported at the top of
``compressai/entropy_models/entropy_models.py`` but used only by
``GaussianConditional`` (``scipy.stats.norm.ppf``), which pacp_codec does not
use: unless already imported, it is registered so that it executes on first
attribute access (:func:`_defer_scipy_stats`).

With another CompressAI version, a ``compressai`` that is not a package, or one
already imported, nothing changes and CompressAI is imported the usual way.
``tests/test_compressai_import.py`` checks that the codec writes the same
bytes either way and that ``torch_geometric`` stays out of ``pacp encode``.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types

#: The CompressAI release whose layout this module relies on (pyproject pins it).
SUPPORTED_VERSION = "1.2.8"

_entropy_coder = "ans"
_available_entropy_coders = ["ans"]


def set_entropy_coder(entropy_coder: str) -> None:
    """Sets the default entropy coder of new entropy models (``compressai.set_entropy_coder``)."""
    global _entropy_coder
    if entropy_coder not in _available_entropy_coders:
        raise ValueError(
            f'Invalid entropy coder "{entropy_coder}", choose from({", ".join(_available_entropy_coders)}).'
        )
    _entropy_coder = entropy_coder


def get_entropy_coder() -> str:
    """The default entropy coder's name (``compressai.get_entropy_coder``)."""
    return _entropy_coder


def available_entropy_coders() -> list[str]:
    """The entropy coders that can be used (``compressai.available_entropy_coders``)."""
    return _available_entropy_coders


def _submodule(name: str) -> types.ModuleType:
    """``compressai.NAME`` imported on first access, as ``compressai/__init__.py`` would have imported it."""
    if name.startswith("__"):
        raise AttributeError(f"module 'compressai' has no attribute {name!r}")
    try:
        return importlib.import_module(f"compressai.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"compressai.{name}":
            raise
        raise AttributeError(f"module 'compressai' has no attribute {name!r}") from None


def _defer_scipy_stats() -> None:
    """Registers scipy.stats, if installed and not imported yet, as a module that executes on first attribute access.

    The module is made from its own spec (``__spec__``, ``__path__`` ... are
    set, which is all that an ``import`` statement or a submodule import reads
    of a module already in ``sys.modules``); a module ``__getattr__`` (PEP 562)
    executes it in place when any other attribute is first asked for. As in an
    import, another thread that asks meanwhile waits for the execution, the
    module's own code sees itself partially initialised, and an error removes
    it from ``sys.modules``. (:class:`importlib.util.LazyLoader` cannot serve:
    it loads on any attribute access, and ``import scipy.stats`` itself reads
    ``__spec__``.)
    """
    if "scipy.stats" in sys.modules or importlib.util.find_spec("scipy") is None:
        return
    spec = importlib.util.find_spec("scipy.stats")  # imports the small scipy package itself
    if spec is None or not hasattr(spec.loader, "exec_module"):
        return
    module = importlib.util.module_from_spec(spec)
    lock, executing = threading.RLock(), []

    def load(name: str):
        with lock:
            if executing:  # this thread, from the module's own code
                raise AttributeError(f"partially initialized module 'scipy.stats' has no attribute {name!r}")
            if module.__dict__.get("__getattr__") is load:
                executing.append(True)
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    sys.modules.pop("scipy.stats", None)
                    raise
                finally:
                    executing.clear()
                    if module.__dict__.get("__getattr__") is load:
                        del module.__getattr__
        return getattr(module, name)

    module.__getattr__ = load
    sys.modules["scipy.stats"] = module
    sys.modules["scipy"].stats = module


def _install() -> bool:
    """Registers ``compressai`` without running its ``__init__.py``; False where that is not done."""
    if "compressai" in sys.modules:
        return False
    spec = importlib.util.find_spec("compressai")
    if spec is None or spec.submodule_search_locations is None:
        return False
    package = importlib.util.module_from_spec(spec)
    sys.modules["compressai"] = package
    try:
        version = importlib.import_module("compressai.version").__version__
    except (ImportError, AttributeError):
        version = None
    if version != SUPPORTED_VERSION:
        del sys.modules["compressai"]
        sys.modules.pop("compressai.version", None)
        return False
    if importlib.util.find_spec("range_coder") is not None:
        _available_entropy_coders.append("rangecoder")
    package.__version__ = version
    package.get_entropy_coder = get_entropy_coder
    package.set_entropy_coder = set_entropy_coder
    package.available_entropy_coders = available_entropy_coders
    package.__getattr__ = _submodule
    _defer_scipy_stats()
    return True


#: Whether ``compressai`` was registered here (False: it is, or will be, imported the usual way).
DEFERRED = _install()
