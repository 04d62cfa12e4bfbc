"""Adapting the prefill to one coder's codes while they code (the page's "Adapt to my codes").

The prefill keeps the participant's rows (``pipelines.read.perception.ParticipantRows``: the
estimate and its features per depth frame), so refitting needs no second pass over the depth:
the coder's codes so far become labels (``pipelines.read.labels.label_rows``), ``adapt`` fits
P(Looking), and θ where there are enough θ labels, on top of the base model
(``pipelines.read.adapt``), and ``pipelines.read.prefill.proposals`` proposes again from the same
rows. Every adapt starts from the base model with all the codes so far.

The base model's own answer for the rows does not change from one adapt to the next, and it is
most of the cost of proposing (a 20-minute session has 36,000 rows): it is computed once
(``Adapter.warm``, which the page runs in the background when it opens) and handed to
``proposals`` each time.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipelines.annotation.codes import Prefill, Scheme
from pipelines.read.adapt import MIN_PER_CLASS, AdaptedFusion, adapt
from pipelines.read.labels import label_rows
from pipelines.read.perception import ParticipantRows
from pipelines.read.prefill import proposals
from pipelines.read.s5_fusion import HyeFusion


@dataclass(frozen=True)
class AdaptResult:
    """What one adapt did."""

    frames: int
    """Coded frames learnt from (those with an estimate of the participant's head)."""
    looking: int
    not_looking: int
    reproposed: int
    """Frames not yet coded that have a proposal from the adapted model."""
    changed: int
    """Of those, the frames whose proposal differs from the one shown before."""
    seconds: float
    yaw_adapted: bool
    """Whether θ itself was adapted (enough θ labels), not only P(Looking)."""

    def line(self) -> str:
        theta = ", θ too" if self.yaw_adapted else ""
        return (
            f"adapted on {self.frames} frames (L {self.looking} / !L {self.not_looking}{theta}); "
            f"re-proposed {self.reproposed} uncoded frames, {self.changed} changed; {self.seconds:.1f} s"
        )


def _share(a: int, b: int) -> float | None:
    return None if a + b == 0 else a / (a + b)


@dataclass(frozen=True)
class Acceptance:
    """Of the frames this coder coded where a proposal was shown: how many they confirmed and how
    many they changed, overall and since the last adapt (``adapts`` so far)."""

    confirmed: int
    changed: int
    confirmed_since: int = 0
    changed_since: int = 0
    adapts: int = 0

    @property
    def rate(self) -> float | None:
        """The share confirmed (None: no proposal decided yet)."""
        return _share(self.confirmed, self.changed)

    @property
    def rate_since(self) -> float | None:
        return _share(self.confirmed_since, self.changed_since)

    def line(self) -> str:
        def part(rate: float | None, yes: int, no: int) -> str:
            if rate is None:
                return "none decided yet"
            return f"{100 * rate:.0f} % accepted ({yes} confirmed, {no} changed)"

        text = "proposals: " + part(self.rate, self.confirmed, self.changed)
        if self.adapts:
            text += " · since the last adapt: " + part(self.rate_since, self.confirmed_since, self.changed_since)
        return text


class Adapter:
    """Refits the prefill's model to a coder's codes on the prefill's rows.

    ``model`` is the model file the prefill came from (None: the shipped one); an adapted model's
    own base is what each adapt starts from. ``yaw``: adapt θ too when there are enough θ labels (off, as
    for ``gazewoz hye adapt``: see ``pipelines.read.adapt``)."""

    def __init__(
        self, rows: ParticipantRows, model: Path | None = None, *, base: Any = None, yaw: bool = False
    ) -> None:
        self.rows, self.model, self.yaw = rows, model, yaw
        self._base = base
        self._answer: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._warming = threading.Lock()

    def warm(self) -> None:
        """Load the base model and answer the rows with it (once). ValueError: no usable model."""
        with self._warming:
            if self._answer is not None:
                return
            base = self._base
            if base is None:
                from pipelines.read.model import load_models

                base, _fine, status = load_models(self.model)
                if base is None:
                    raise ValueError(f"cannot adapt: {status}")
            if isinstance(base, AdaptedFusion):
                base = base.base
            self._base = base
            known = self.rows.X[self.rows.known]
            self._answer = base.predict(known, return_std=True) if len(known) else (np.zeros(0), np.zeros(0))

    @property
    def base(self) -> HyeFusion:
        self.warm()
        return self._base

    def fit(
        self, scheme: Scheme, t_ns: NDArray[np.int64], code: NDArray[np.int16]
    ) -> tuple[AdaptedFusion, dict[str, object], Prefill]:
        """The model adapted to ``code`` (the looking group's code per timeline frame, -1 uncoded),
        what it was fitted on, and the proposals it makes for every frame. ValueError: too few
        coded frames of Looking or of Not Looking."""
        data = label_rows(self.rows, t_ns, code, scheme)
        yes = int(data.looking.sum())
        no = len(data) - yes
        if min(yes, no) < MIN_PER_CLASS:
            raise ValueError(
                f"cannot adapt yet: {yes} frames coded Looking and {no} Not Looking where the participant's "
                f"head is seen; each needs at least {MIN_PER_CLASS}"
            )
        adapted, record = adapt(self.base, data, yaw=self.yaw)
        # proposing from the base's answer for the rows, computed once
        return adapted, record, proposals(self.rows, scheme, t_ns, adapted, self._answer)
