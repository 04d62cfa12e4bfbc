"""The head-yaw model file: where the shipped one lies, and loading one with its checks.

A model file (``gazewoz hye train``) holds the fusion and the fine forest its training set was
collected with; a forest file (``hye train-fine``) holds a fine forest alone. Both carry a JSON
card (``pipelines.session.model_io``) naming the features they were fitted on, which must be the
ones this gazewoz computes: a model of other features is refused, not run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipelines.errors import UserError

DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "hye.joblib"
"""The shipped model (fusion and fine forest)."""


def load(path: Path | None = None) -> tuple[Any, Any, dict[str, Any]]:
    """(fusion, fine forest, card) of a model file (default: the shipped one); either estimator
    may be None. A file of other features than this gazewoz computes raises ``UserError``."""
    from pipelines.read.s4_fine import FEATURE_BANK
    from pipelines.read.s5_fusion import FEATURES_25
    from pipelines.session.model_io import load_model

    path = path or DEFAULT_MODEL
    model, card = load_model(path, None)
    kind = card.get("kind", "")
    if kind == "FineForest":
        if card.get("features") != FEATURE_BANK:
            raise UserError(f"{path}: a fine forest on other depth features than this gazewoz computes; retrain it")
        return None, model, card
    if card.get("features") != list(FEATURES_25) or not isinstance(model, dict):
        raise UserError(f"{path}: the model expects other features than this gazewoz computes; retrain it")
    if model.get("fine") is not None and card.get("fine_features") != FEATURE_BANK:
        raise UserError(f"{path}: its fine forest uses other depth features than this gazewoz computes; retrain it")
    return model.get("fusion"), model.get("fine"), card


def load_models(path: Path | None = None) -> tuple[Any, Any, str]:
    """(fusion, fine, status) of the head-yaw model; (None, None, why) if it cannot be loaded, for
    those that run without it (the console tracks people, Looking unknown) or say why they cannot."""
    p = path or DEFAULT_MODEL
    if not p.exists():
        return None, None, f"no head-yaw model at {p}: Looking unavailable"
    try:
        fusion, fine, _card = load(path)
    except Exception as e:  # a model of another version, a file being replaced: run without it
        return None, None, f"head-yaw model not usable ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
    if fusion is None:
        return None, fine, f"{p.name} holds no fusion estimator: Looking unavailable"
    return fusion, fine, f"head-yaw model {p.name}"


def fine_sha256(path: Path, card: dict[str, Any]) -> str:
    """Which forest a file holds: a forest file's own sha256, or the one a model card records."""
    from pipelines.session.model_io import file_sha256

    return file_sha256(path) if card.get("kind") == "FineForest" else str(card.get("fine_sha256", ""))
