"""Files of the Read pipeline: training datasets (.npz) and fitted models (joblib + JSON card)."""

from __future__ import annotations

import json
import os
import platform
from dataclasses import fields
from pathlib import Path
from typing import Any

import joblib
import numpy as np

from pipelines.session.errors import SessionError
from pipelines.session.metadata import software_version

MODEL_FORMAT = 2
"""The model files this gazewoz writes: 2 may hold a fusion adapted to a lab's coders (``hye adapt``)."""
READABLE_FORMATS = (1, 2)
"""1: a fusion and a fine forest, as ``hye train`` wrote them before adapted models."""


def save_dataset(data: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **{f.name: np.asarray(getattr(data, f.name)) for f in fields(data)})
    os.replace(tmp, path)


def _field(value: np.ndarray) -> Any:
    if value.ndim == 0:  # a string saved by save_dataset
        return value.item()
    return tuple(value.tolist()) if value.dtype.kind == "U" else value


def load_dataset(cls: type, path: Path) -> Any:
    try:
        with np.load(path) as z:
            missing = [f.name for f in fields(cls) if f.name not in z.files]
            if missing:
                raise SessionError(f"{path}: a dataset of another gazewoz version (no {missing[0]}); collect it again")
            data = cls(**{f.name: _field(z[f.name]) for f in fields(cls)})
    except FileNotFoundError:
        raise SessionError(f"{path}: no such file") from None
    except SessionError:
        raise
    except Exception as e:
        raise SessionError(f"{path}: not a gazewoz head-yaw dataset ({type(e).__name__})") from None
    if list(getattr(data, "feature_names", [])) != list(getattr(cls, "feature_names", [])):
        raise SessionError(f"{path}: a dataset of other features than this gazewoz computes; collect it again")
    return data


def card_path(path: Path) -> Path:
    return path.with_suffix(".json")


def save_model(model: Any, path: Path, card: dict[str, Any]) -> None:
    """The model (joblib) and its card (JSON next to it): features, hyperparameters, data, versions."""
    import scipy
    import sklearn

    full = {
        "format": MODEL_FORMAT,
        "gazewoz": software_version(),
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "scikit-learn": sklearn.__version__,
        },
        **card,
    }
    tmp = path.with_name(f".{path.name}.partial")
    joblib.dump({"format": MODEL_FORMAT, "model": model, "card": full}, tmp, compress=3)
    os.replace(tmp, path)
    card_path(path).write_text(json.dumps(full, indent=2, sort_keys=True) + "\n")


def file_sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# Where the estimators' classes lived before the core was grouped by the data flow: models pickled
# then name these modules, so they are looked up under their present names.
_MOVED = {
    "pipelines.s4_fine": "pipelines.read.s4_fine",
    "pipelines.s5_fusion": "pipelines.read.s5_fusion",
}


def _alias_moved_modules() -> None:
    import importlib
    import sys

    for old, new in _MOVED.items():
        sys.modules.setdefault(old, importlib.import_module(new))


def load_model(path: Path, feature_names: list[str] | None) -> tuple[Any, dict[str, Any]]:
    """Load a model, refusing one of another format or with other features (one clear line);
    ``feature_names`` None leaves the feature check to the caller."""
    _alias_moved_modules()
    try:
        blob = joblib.load(path)
    except FileNotFoundError:
        raise SessionError(f"{path}: no such model file") from None
    except Exception as e:
        raise SessionError(f"{path}: not a gazewoz model ({type(e).__name__})") from None
    fmt = blob.get("format", "?") if isinstance(blob, dict) else "?"
    if fmt not in READABLE_FORMATS or "model" not in blob:
        raise SessionError(
            f"{path}: a model of another gazewoz version (format {fmt}, this one reads "
            f"{' and '.join(map(str, READABLE_FORMATS))}); retrain it with `gazewoz hye train`"
        )
    card = blob.get("card", {})
    if feature_names is not None and card.get("features") != feature_names:
        raise SessionError(f"{path}: the model expects other features than this gazewoz computes; retrain it")
    return blob["model"], card
