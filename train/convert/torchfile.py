"""Read PyTorch ``torch.save`` files (OFT's and CogVLA's ``*--{step}_checkpoint.pt`` component
files) into numpy arrays, without torch.

The zip format torch has written since 1.6: ``<root>/data.pkl`` (a pickle whose tensors are
persistent references to storages), ``<root>/data/<key>`` (each storage's raw bytes),
``<root>/byteorder``. The unpickler here resolves only an allowlist of globals (ordered dicts,
torch's tensor and parameter rebuild functions, the typed storage classes), as
``torch.load(weights_only=True)`` does, so a file cannot run code on load. Anything else (a pickled
module, an optimizer, the pre-1.6 legacy format) gets an error that says what was found; with torch
installed (the optional ``torch`` extra), legacy files fall back to ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import collections
import pickle
import zipfile

import ml_dtypes
import numpy as np


class TorchFileError(ValueError):
    """A .pt file that is not a plain tensor dictionary in torch's zip format; the message names the file."""


_STORAGE_DTYPES = {
    "FloatStorage": np.float32, "DoubleStorage": np.float64, "HalfStorage": np.float16,
    "BFloat16Storage": ml_dtypes.bfloat16, "LongStorage": np.int64, "IntStorage": np.int32,
    "ShortStorage": np.int16, "CharStorage": np.int8, "ByteStorage": np.uint8, "BoolStorage": np.bool_,
}


class _StorageType:
    def __init__(self, name: str):
        self.name, self.dtype = name, np.dtype(_STORAGE_DTYPES[name])


class _Storage:
    """One storage: its bytes read from the archive on first use."""

    def __init__(self, zf: zipfile.ZipFile, member: str, dtype: np.dtype, numel: int):
        self.zf, self.member, self.dtype, self.numel = zf, member, dtype, numel
        self._array = None

    def array(self) -> np.ndarray:
        if self._array is None:
            raw = self.zf.read(self.member)
            if len(raw) < self.numel * self.dtype.itemsize:
                raise TorchFileError(f"{self.zf.filename}: storage {self.member} holds {len(raw)} bytes; "
                                     f"{self.numel} x {self.dtype} need {self.numel * self.dtype.itemsize}")
            self._array = np.frombuffer(raw, self.dtype, count=self.numel)
        return self._array


def _rebuild_tensor(storage: _Storage, offset: int, size, stride, *_rest):
    base = storage.array()
    size, stride = tuple(int(s) for s in size), tuple(int(s) for s in stride)
    if not size:
        return np.array(base[offset])
    span = offset + 1 + sum((n - 1) * s for n, s in zip(size, stride))
    if min(size) > 0 and span > base.size:
        raise TorchFileError(f"{storage.zf.filename}: a tensor of size {size}, stride {stride} at offset {offset} "
                             f"runs past its storage of {base.size} elements")
    view = np.lib.stride_tricks.as_strided(base[offset:], size, tuple(s * base.itemsize for s in stride))
    return np.array(view)  # own the memory, C-contiguous


def _rebuild_parameter(data, requires_grad=None, backward_hooks=None, *_rest):
    return data


_GLOBALS = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch._utils", "_rebuild_parameter_with_state"): _rebuild_parameter,
}


class _Unpickler(pickle.Unpickler):
    def __init__(self, fh, zf: zipfile.ZipFile, root: str, path: str):
        super().__init__(fh)
        self.zf, self.root, self.path = zf, root, path
        self.storages: dict[str, _Storage] = {}

    def find_class(self, module, name):
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(name)
        fn = _GLOBALS.get((module, name))
        if fn is None:
            raise TorchFileError(f"{self.path}: the pickle refers to {module}.{name}, which a tensor dictionary "
                                 f"does not need; only plain state dicts (names to tensors) are read")
        return fn

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) >= 5 and pid[0] == "storage"):
            raise TorchFileError(f"{self.path}: unexpected persistent id {pid!r} (expected ('storage', ...))")
        _, stype, key, _location, numel = pid[:5]
        if not isinstance(stype, _StorageType):
            raise TorchFileError(f"{self.path}: storage {key} has type {stype!r}; expected one of {sorted(_STORAGE_DTYPES)}")
        if key not in self.storages:
            self.storages[key] = _Storage(self.zf, f"{self.root}/data/{key}", stype.dtype, int(numel))
        return self.storages[key]


def _flatten(obj, prefix: str, out: dict, path: str) -> None:
    if isinstance(obj, np.ndarray):
        out[prefix] = obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TorchFileError(f"{path}: key {k!r} under {prefix or '<top>'!r} is not a string")
            _flatten(v, f"{prefix}.{k}" if prefix else k, out, path)
    else:
        raise TorchFileError(f"{path}: {prefix or '<top>'} holds a {type(obj).__name__}; only tensors and dicts of tensors are read")


def load(path: str) -> dict[str, np.ndarray]:
    """A .pt state dict as {dotted name: numpy array}, dtypes kept (bf16 as ml_dtypes.bfloat16).
    Nested dicts are flattened with dots."""
    if not zipfile.is_zipfile(path):
        return _legacy(path)
    with zipfile.ZipFile(path) as zf:
        pkls = [n for n in zf.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pkls) != 1:
            raise TorchFileError(f"{path}: a zip file, but not torch's format (expected one <root>/data.pkl; "
                                 f"found {pkls or 'none'})")
        root = pkls[0].split("/")[0]
        order = f"{root}/byteorder"
        if order in zf.namelist() and zf.read(order).strip() != b"little":
            raise TorchFileError(f"{path}: written big-endian ({zf.read(order)!r}); only little-endian files are read")
        with zf.open(pkls[0]) as fh:
            try:
                obj = _Unpickler(fh, zf, root, path).load()
            except TorchFileError:
                raise
            except (pickle.UnpicklingError, EOFError, AttributeError, TypeError, ValueError) as e:
                raise TorchFileError(f"{path}: data.pkl could not be read ({type(e).__name__}: {e})") from None
        out: dict[str, np.ndarray] = {}
        _flatten(obj, "", out, path)
    return out


def _legacy(path: str) -> dict[str, np.ndarray]:
    try:
        import torch
    except ImportError:
        raise TorchFileError(f"{path}: not torch's zip format (a pre-1.6 legacy file, or not a torch file at all); "
                             f"install the optional torch extra to read legacy files with "
                             f"torch.load(weights_only=True)") from None
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types; the message carries them
        raise TorchFileError(f"{path}: torch.load(weights_only=True) failed: {e}") from None
    out: dict[str, np.ndarray] = {}
    flat: dict = {}
    _flatten_torch(sd, "", flat)
    for k, t in flat.items():
        if t.dtype == torch.bfloat16:
            out[k] = t.view(torch.int16).numpy().view(ml_dtypes.bfloat16)
        else:
            out[k] = t.numpy()
    return out


def _flatten_torch(obj, prefix, out):
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten_torch(v, f"{prefix}.{k}" if prefix else str(k), out)
    else:
        out[prefix] = obj.detach().cpu()
