"""A restricted unpickler for GMR's retarget files: builtins and numeric numpy arrays only.

`pickle.load` calls whatever callable a file names, so a `.pkl` from anywhere could run code
when opened. GMR writes a dict of floats, strings, lists and numpy arrays; rebuilding those
needs only numpy's array and scalar reconstructors and `numpy.dtype`. This unpickler resolves
exactly those names (numpy 1 and 2 spellings) and refuses every other global, and refuses dtypes
that hold Python objects, so nothing in the file can reach a function it names.
"""

from __future__ import annotations

import collections
import io
import pickle

import numpy as np

MAX_PICKLE_BYTES = 1 << 30
"""Largest `.pkl` read (1 GiB); GMR clips are a few MB."""


class Refused(pickle.UnpicklingError):
    """The file names something outside the allowlist (it was not run)."""


def _dtype(*args, **kwargs) -> np.dtype:
    dtype = np.dtype(*args, **kwargs)
    if dtype.hasobject:
        raise Refused(f"dtype {dtype} holds Python objects")
    return dtype


def _numpy_globals() -> dict[tuple[str, str], object]:
    import importlib

    try:  # numpy 2; files written under numpy 1 name numpy.core, which maps to the same
        multiarray = importlib.import_module("numpy._core.multiarray")
    except ImportError:
        multiarray = importlib.import_module("numpy.core.multiarray")
    allowed = {
        "_reconstruct": multiarray._reconstruct,
        "scalar": multiarray.scalar,
    }
    out: dict[tuple[str, str], object] = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        out.update({(mod, name): fn for name, fn in allowed.items()})
    for mod in ("numpy.core.numeric", "numpy._core.numeric"):
        out[(mod, "_frombuffer")] = _frombuffer
    out[("numpy", "ndarray")] = np.ndarray
    out[("numpy", "dtype")] = _dtype
    out[("_codecs", "encode")] = _latin1
    out[("collections", "OrderedDict")] = collections.OrderedDict
    return out


def _latin1(text: str, encoding: str = "latin1") -> bytes:
    """`_codecs.encode` as protocols 0-2 use it for bytes (latin-1 only)."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise Refused("refused a codec other than latin-1")
    return text.encode("latin-1")


def _frombuffer(buf, dtype, shape, order) -> np.ndarray:
    """Protocol 5 array reconstructor of numpy, with the dtype checked."""
    if not isinstance(dtype, np.dtype) or dtype.hasobject:
        raise Refused("array buffer with a non-numeric dtype")
    return np.frombuffer(buf, dtype=dtype).reshape(shape, order=order).copy()


class RestrictedUnpickler(pickle._Unpickler):
    """Unpickles builtins and numeric numpy arrays; any other global is `Refused`.

    Built on the pure-Python unpickler: the C one sizes its memo table from an index in the
    file, so one corrupted `LONG_BINPUT` asks it for gigabytes (found by the fuzz tests); here
    the memo is a dict, and a damaged file costs only its own length.
    """

    _ALLOWED = None

    def find_class(self, module: str, name: str) -> object:
        """The allowed reconstructor for `module.name`, or refuse."""
        if RestrictedUnpickler._ALLOWED is None:
            RestrictedUnpickler._ALLOWED = _numpy_globals()
        try:
            return RestrictedUnpickler._ALLOWED[(module, name)]
        except KeyError:
            raise Refused(f"refused to load {module}.{name}") from None

    def persistent_load(self, pid: object) -> object:
        """Persistent ids name external objects: never in a GMR file."""
        raise Refused("refused a persistent id")


def restricted_loads(data: bytes) -> object:
    """Unpickle `data` with `RestrictedUnpickler` (from memory: lengths in it cannot allocate)."""
    return RestrictedUnpickler(io.BytesIO(data)).load()
