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

from .errors import SessionError
from .metadata import software_version

MODEL_FORMAT = 1


def save_dataset(data: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **{f.name: np.asarray(getattr(data, f.name)) for f in fields(data)})
    os.replace(tmp, path)


def load_dataset(cls: type, path: Path) -> Any:
    try:
        with np.load(path) as z:
            return cls(
                **{f.name: (tuple(z[f.name].tolist()) if f.name == "feature_names" else z[f.name]) for f in fields(cls)}
            )
    except FileNotFoundError:
        raise SessionError(f"{path}: no such file") from None
    except Exception as e:
        raise SessionError(f"{path}: not a gazewoz head-yaw dataset ({type(e).__name__})") from None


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


def load_model(path: Path, feature_names: list[str]) -> tuple[Any, dict[str, Any]]:
    """Load a model, refusing one of another format or with other features (one clear line)."""
    try:
        blob = joblib.load(path)
    except FileNotFoundError:
        raise SessionError(f"{path}: no such model file") from None
    except Exception as e:
        raise SessionError(f"{path}: not a gazewoz model ({type(e).__name__})") from None
    fmt = blob.get("format", "?") if isinstance(blob, dict) else "?"
    if fmt != MODEL_FORMAT or "model" not in blob:
        raise SessionError(
            f"{path}: a model of another gazewoz version (format {fmt}, this one reads "
            f"{MODEL_FORMAT}); retrain it with `gazewoz hye train`"
        )
    card = blob.get("card", {})
    if card.get("features") != feature_names:
        raise SessionError(f"{path}: the model expects other features than this gazewoz computes; retrain it")
    return blob["model"], card
