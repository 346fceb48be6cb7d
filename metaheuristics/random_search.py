"""Uniform random search: the floor every method must beat."""

from __future__ import annotations

from collections.abc import Generator

import numpy as np

from .base import Optimizer


class RandomSearch(Optimizer):
    """Uniform random search (Brooks 1958, "A discussion of random methods for seeking maxima").

    Draws batches of ``pop_size`` points uniformly in the box until the budget is spent and
    keeps the best. Any method that does not beat it on a problem has learnt nothing about that
    problem. No options; ``nit`` counts batches.
    """

    name = "random"
    summary = "Uniform random search in the box: the floor every method must beat"
    reference = (
        "S. H. Brooks, A discussion of random methods for seeking maxima, Operations Research "
        "6(2):244-251, 1958"
    )

    def _search(self) -> Generator[np.ndarray, tuple[np.ndarray, np.ndarray], None]:
        while True:  # the base stops asking when the budget is spent
            self.nit += 1
            yield self._uniform(self.pop_size)
