"""The prediction plan of an old patch over its owned vertices, a corrupt order refused."""

from __future__ import annotations

import numpy as np

from coddyac_batch.errors import CorruptArchiveError
from coddyac_batch.patches import owned_prediction as _owned_prediction


def owned_prediction(decoded, owned_rank: np.ndarray, n_owned: int, predictor: str, what: str):
    """:func:`coddyac_batch.patches.owned_prediction`, whose ValueError (the decoded order does not
    name each owned vertex once) means a corrupt patch."""
    try:
        return _owned_prediction(decoded, owned_rank, n_owned, predictor)
    except ValueError as exc:
        raise CorruptArchiveError(f"{what}: {exc}") from None
