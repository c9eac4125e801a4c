"""One model file: weights, normalisation, architecture, joint names, dt, training-data fingerprint, metrics.

Format: a numpy ``.npz`` archive (zip) holding float64 arrays plus one JSON text array ``metadata_json``.

Why ``.npz`` + JSON and not a torch ``.pt``:
- loading runs ``np.load(allow_pickle=False)``: no unpickling at all (not even torch's restricted ``weights_only``
  unpickler), so a model file cannot execute code;
- the controller's path (``FastMLP``) loads it with numpy only: torch is not an install requirement of the package
  and need not be on the vehicle; the torch module is built lazily (``ModelFile.module``) only when asked for;
- it is inspectable with any numpy (``np.load(p)["metadata_json"]``) and stable across torch versions;
- zip CRCs plus a sha256 of the parameter arrays stored in the metadata catch corrupted bytes.

Arrays: ``layer{i}_weight`` (out × in), ``layer{i}_bias``, ``input_mean``, ``input_std``, ``output_scale``,
``output_offset``. Metadata keys: ``format``, ``format_version``, ``architecture`` {n_joints, hidden, activation,
n_inputs, n_outputs, input, output}, ``joint_names``, ``dt``, ``training_data`` {fingerprint, sources, samples...},
``metrics``, ``training``, ``parameters_sha256``, ``created_utc``, ``versions``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from reach_nnmpc.model.fast import FastMLP

if TYPE_CHECKING:
    from reach_nnmpc.model.mlp import DeltaStateMLP

FORMAT = "reach_nnmpc.delta_state_mlp"
FORMAT_VERSION = 1
SUFFIX = ".npz"
DT_TOLERANCE = 1e-9


class ModelFileError(ValueError):
    """A model file that is missing, unreadable, of another format version, or not the model expected."""


# --- fingerprints ---------------------------------------------------------------------------------------------
def fingerprint_arrays(arrays: Iterable[npt.ArrayLike]) -> str:
    """sha256 over the arrays' dtype, shape and bytes (C order): ``"sha256:<hex>"``."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(np.asarray(a))
        h.update(f"{arr.dtype.str}{arr.shape};".encode())
        h.update(arr.tobytes())
    return "sha256:" + h.hexdigest()


def fingerprint_files(paths: Iterable[str | os.PathLike[str]]) -> str:
    """sha256 over the files' bytes (a bag directory: its files in sorted order, names included)."""
    h = hashlib.sha256()
    for p in paths:
        path = Path(p)
        files = sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]
        for f in files:
            h.update((f.relative_to(path).as_posix() if path.is_dir() else f.name).encode() + b"\0")
            with f.open("rb") as fh:
                for chunk in iter(lambda fh=fh: fh.read(1 << 20), b""):  # type: ignore[misc]
                    h.update(chunk)
    return "sha256:" + h.hexdigest()


def _parameter_arrays(fast: FastMLP) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(zip(fast.weights, fast.biases, strict=True)):
        arrays[f"layer{i}_weight"] = np.asarray(w, dtype=np.float64)
        arrays[f"layer{i}_bias"] = np.asarray(b, dtype=np.float64)
    arrays["input_mean"] = np.asarray(fast.input_mean, dtype=np.float64)
    arrays["input_std"] = np.asarray(fast.input_std, dtype=np.float64)
    arrays["output_scale"] = np.asarray(fast.output_scale, dtype=np.float64)
    arrays["output_offset"] = np.asarray(fast.output_offset, dtype=np.float64)
    return arrays


def _parameters_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    return fingerprint_arrays(arrays[k] for k in sorted(arrays))


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None  # strict JSON has no NaN/inf
    if isinstance(value, Path):
        return str(value)
    return value


def _versions() -> dict[str, str]:
    out = {"numpy": np.__version__}
    try:
        from importlib.metadata import version

        out["reach_nnmpc"] = version("reach_nnmpc")
    except Exception:  # not installed as a distribution
        pass
    return out


# --- the loaded model -----------------------------------------------------------------------------------------
class ModelFile:
    """A loaded model: ``.fast`` (numpy, always), ``.module`` (torch, built on first access), ``.metadata``."""

    def __init__(self, path: Path, fast: FastMLP, metadata: dict[str, Any]) -> None:
        self.path = path
        self.fast = fast
        self.metadata = metadata
        self._module: DeltaStateMLP | None = None

    @property
    def module(self) -> DeltaStateMLP:
        if self._module is None:
            self._module = module_from_fast(self.fast)
        return self._module

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.fast.joint_names

    @property
    def dt(self) -> float:
        return self.fast.dt

    def __repr__(self) -> str:
        return f"ModelFile({str(self.path)!r}, {self.fast!r})"


def module_from_fast(fast: FastMLP) -> DeltaStateMLP:
    """A torch ``DeltaStateMLP`` with the weights of ``fast`` (imports torch)."""
    import torch

    from reach_nnmpc.model.mlp import DeltaStateMLP

    module = DeltaStateMLP(n_joints=fast.n_joints, hidden=fast.hidden, activation=fast.activation,
                           joint_names=fast.joint_names, dt=fast.dt)
    with torch.no_grad():
        for layer, w, b in zip(module.linear_layers(), fast.weights, fast.biases, strict=True):
            layer.weight.copy_(torch.from_numpy(np.array(w)))
            layer.bias.copy_(torch.from_numpy(np.array(b)))
        module.input_mean.copy_(torch.from_numpy(np.array(fast.input_mean)))
        module.input_std.copy_(torch.from_numpy(np.array(fast.input_std)))
        module.output_scale.copy_(torch.from_numpy(np.array(fast.output_scale)))
        module.output_offset.copy_(torch.from_numpy(np.array(fast.output_offset)))
    module.eval()
    return module


# --- save -----------------------------------------------------------------------------------------------------
def save_model(
    path: str | os.PathLike[str],
    model: DeltaStateMLP | FastMLP,
    *,
    data_fingerprint: str | None = None,
    data_sources: Sequence[str] = (),
    samples: Mapping[str, int] | None = None,
    metrics: Mapping[str, Any] | None = None,
    training: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``model`` (torch module or FastMLP) and its metadata to ``path`` atomically; returns the path.

    ``data_fingerprint``: e.g. ``fingerprint_files(bags)`` or ``fingerprint_arrays(...)`` of the dataset.
    ``samples``: e.g. {"train": 9000, "validation": 2400}. ``metrics`` / ``training`` / ``extra``: JSON-able dicts.
    """
    fast = model if isinstance(model, FastMLP) else FastMLP.from_module(model)
    arrays = _parameter_arrays(fast)
    metadata: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "architecture": {
            "n_joints": fast.n_joints,
            "hidden": list(fast.hidden),
            "activation": fast.activation,
            "n_inputs": 3 * fast.n_joints,
            "n_outputs": 2 * fast.n_joints,
            "input": "[q (rad), dq (rad/s), u (N·m)] per joint, normalised (x - input_mean) / input_std",
            "output": "[dq_step (rad), ddq_step (rad/s)] = output_offset + output_scale * tanh(z)",
        },
        "joint_names": list(fast.joint_names),
        "dt": fast.dt,
        "training_data": {"fingerprint": data_fingerprint, "sources": [str(s) for s in data_sources],
                          "samples": dict(samples or {})},
        "metrics": dict(metrics or {}),
        "training": dict(training or {}),
        "parameters_sha256": _parameters_sha256(arrays),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "versions": _versions(),
    }
    if extra:
        metadata["extra"] = dict(extra)
    text = json.dumps(_jsonable(metadata), indent=1, sort_keys=True, allow_nan=False)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    cast(Any, np.savez_compressed)(buf, metadata_json=np.array(text), **arrays)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")  # same directory: os.replace is atomic
    try:
        with tmp.open("wb") as fh:  # created with the umask's permissions
            fh.write(buf.getvalue())
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


# --- load -----------------------------------------------------------------------------------------------------
def packaged_model_path(mount: str = "upright") -> Path:
    """The default model shipped in the package for the arm's ``mount`` (reach_nnmpc/data/default_model.* for
    ``"upright"``, default_model_inverted.* for ``"inverted"``; .npz preferred); the one lookup behind nnmpc_node's
    empty ``model_path``, ``bench mpc``, ``bench control``, the controller replay and ``bench/tune_control.py``. The
    mount is known where the arm is installed, and each model was trained on data of its mount
    (tools/make_default_model.sh). Raises ``ModelFileError`` when the package has none."""
    if mount not in ("upright", "inverted"):
        raise ModelFileError(f"mount must be 'upright' or 'inverted', got {mount!r}")
    data = Path(__file__).resolve().parent.parent / "data"
    stem = "default_model" if mount == "upright" else "default_model_inverted"
    found = sorted(data.glob(f"{stem}.*"), key=lambda f: (f.suffix != SUFFIX, f.name))
    if not found:
        raise ModelFileError(f"no packaged default model for the {mount} mount in {data}")
    return found[0]


def load_model(
    path: str | os.PathLike[str],
    expect_joints: Sequence[str] | None = None,
    expect_dt: float | None = None,
) -> ModelFile:
    """Read and validate a model file. Raises ``ModelFileError`` with the reason on any problem."""
    p = Path(path)
    if not p.exists():
        raise ModelFileError(f"model file {p} does not exist")
    if not p.is_file():
        raise ModelFileError(f"model file {p} is not a file")
    with p.open("rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":
        raise ModelFileError(f"{p} is corrupt or not a reach_nnmpc model file (not an .npz archive: starts with "
                             f"{magic!r})")
    try:
        with np.load(p, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except Exception as exc:  # zip / zlib / npy header / CRC errors, truncated files: all mean "corrupt"
        raise ModelFileError(f"{p} is corrupt or not a reach_nnmpc model file ({type(exc).__name__}: {exc})") from exc
    if "metadata_json" not in data:
        raise ModelFileError(f"{p} is not a reach_nnmpc model file (no metadata_json)")
    try:
        metadata = json.loads(str(data.pop("metadata_json")[()]))
    except (ValueError, TypeError) as exc:
        raise ModelFileError(f"{p}: corrupt metadata ({exc})") from exc
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        got = metadata.get("format") if isinstance(metadata, dict) else type(metadata).__name__
        raise ModelFileError(f"{p} is not a reach_nnmpc model file (format {got!r}, expected {FORMAT!r})")
    version = metadata.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{p}: model file format version {version!r} is not supported (this package reads "
                             f"version {FORMAT_VERSION}); re-train or convert the model")
    fast = _fast_from_arrays(p, data, metadata)
    if expect_joints is not None and tuple(expect_joints) != fast.joint_names:
        raise ModelFileError(f"{p}: model joints {list(fast.joint_names)} do not match the expected joints "
                             f"{list(expect_joints)} (names and order)")
    if expect_dt is not None and abs(float(expect_dt) - fast.dt) > DT_TOLERANCE:
        raise ModelFileError(f"{p}: model dt {fast.dt} s does not match the expected control period {expect_dt} s")
    return ModelFile(p, fast, metadata)


def _fast_from_arrays(p: Path, data: dict[str, np.ndarray], metadata: dict[str, Any]) -> FastMLP:
    try:
        arch = metadata["architecture"]
        n_joints = int(arch["n_joints"])
        hidden = [int(h) for h in arch["hidden"]]
        activation = str(arch["activation"])
        joint_names = [str(j) for j in metadata["joint_names"]]
        dt = float(metadata["dt"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{p}: incomplete metadata ({type(exc).__name__}: {exc})") from exc
    if len(joint_names) != n_joints:
        raise ModelFileError(f"{p}: {len(joint_names)} joint names for n_joints={n_joints}")
    n_layers = len(hidden) + 1
    expected = {f"layer{i}_{kind}" for i in range(n_layers) for kind in ("weight", "bias")}
    expected |= {"input_mean", "input_std", "output_scale", "output_offset"}
    if set(data) != expected:
        raise ModelFileError(f"{p}: arrays {sorted(data)} do not match the architecture {hidden} "
                             f"(missing {sorted(expected - set(data))}, unexpected {sorted(set(data) - expected)})")
    sizes = [3 * n_joints, *hidden, 2 * n_joints]
    for i in range(n_layers):
        w, b = data[f"layer{i}_weight"], data[f"layer{i}_bias"]
        if w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
            raise ModelFileError(f"{p}: layer {i} has shapes {w.shape} / {b.shape}, the architecture "
                                 f"{sizes} needs {(sizes[i + 1], sizes[i])} / {(sizes[i + 1],)}")
    stored = metadata.get("parameters_sha256")
    if stored != _parameters_sha256(data):
        raise ModelFileError(f"{p}: parameter checksum mismatch (corrupt or edited file)")
    try:
        return FastMLP(
            weights=[data[f"layer{i}_weight"] for i in range(n_layers)],
            biases=[data[f"layer{i}_bias"] for i in range(n_layers)],
            input_mean=data["input_mean"],
            input_std=data["input_std"],
            output_scale=data["output_scale"],
            output_offset=data["output_offset"],
            joint_names=joint_names,
            dt=dt,
            activation=activation,
        )
    except ValueError as exc:
        raise ModelFileError(f"{p}: invalid model parameters ({exc})") from exc
