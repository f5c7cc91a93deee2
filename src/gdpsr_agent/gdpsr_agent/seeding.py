"""Seeds as learners' checkpoints store them."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["seed_to_json"]


def seed_to_json(seed: Any) -> int | None:
    """A learner's ``random_state`` as a checkpoint stores it: an int, or None for anything else.

    A Generator or None cannot be stored as such; a learner rebuilt from None draws fresh
    entropy, so only integer seeds make a checkpoint reproducible.
    """
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
        return int(seed)
    return None
