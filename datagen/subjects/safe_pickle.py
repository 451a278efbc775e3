"""Load pickles that should hold only numpy arrays and plain containers (THUman2.0's smplx_param.pkl).

Unpickling runs whatever callables the stream names, so a downloaded .pkl could run code. This unpickler
resolves only the few numpy reconstruction functions (both numpy 1's `numpy.core` and numpy 2's
`numpy._core` spellings, mapped to whichever numpy is installed) and refuses every other global with an
InputError, before anything is called.
"""

from __future__ import annotations

import importlib
import pickle
from pathlib import Path

import numpy as np

from datagen.core.errors import InputError

# (module without the numpy core prefix, name). "CORE" stands for numpy.core / numpy._core.
_ALLOWED = {
    ("CORE.multiarray", "_reconstruct"),
    ("CORE.multiarray", "scalar"),
    ("CORE.numeric", "_frombuffer"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("collections", "OrderedDict"),
    ("_codecs", "encode"),  # protocol-2 pickles from Python 3 spell bytes as _codecs.encode(str, "latin1")
}
# Python 2 names that protocol-2 pickles use for builtins (the stock unpickler maps them the same way).
_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}
_CORE = "numpy._core" if int(np.__version__.split(".")[0]) >= 2 else "numpy.core"


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def __init__(self, file, path: Path):
        super().__init__(file, encoding="latin1")  # Python 2 pickles of numpy arrays need latin1
        self._path = path

    def find_class(self, module: str, name: str):
        module = _PY2_MODULES.get(module, module)
        key_module = module
        for prefix in ("numpy._core", "numpy.core"):
            if module == prefix or module.startswith(prefix + "."):
                key_module = "CORE" + module[len(prefix):]
                module = _CORE + module[len(prefix):]
                break
        if (key_module, name) not in _ALLOWED:
            raise InputError(
                f"pickle refers to '{module}.{name}', which is refused for safety "
                "(only numpy arrays and plain containers are loaded)",
                self._path,
            )
        return getattr(importlib.import_module(module), name)

    def persistent_load(self, pid):
        raise InputError("pickle uses persistent ids, which are refused for safety", self._path)


def load_numpy_pickle(path: str | Path) -> object:
    """The unpickled object; InputError for a missing file, a refused global or a corrupt stream."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pickle file not found", path)
    try:
        with path.open("rb") as f:
            return _NumpyOnlyUnpickler(f, path).load()
    except InputError:
        raise
    except Exception as e:  # a truncated or corrupt stream raises many types; all mean "cannot read"
        raise InputError(f"pickle cannot be read ({type(e).__name__}: {e})", path) from None
