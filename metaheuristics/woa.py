"""Whale Optimization Algorithm (WOA).

S. Mirjalili, A. Lewis, "The Whale Optimization Algorithm", Advances in Engineering Software
95:51-67, 2016, doi:10.1016/j.advengsoft.2016.01.008. Equation numbers are the paper's
(section 2.2).
"""

from __future__ import annotations

import math
from collections.abc import Generator

import numpy as np

from .base import Optimizer


class WOA(Optimizer):
    """Whale Optimization Algorithm (Mirjalili & Lewis 2016).

    Per iteration t = 1..T, for every whale, with a = 2 - 2t/T, A = 2 a r1 - a and C = 2 r2
    (eqs 2.3, 2.4) and p ~ U(0, 1):

    * p < 0.5 and |A| >= 1, search for prey around a random whale X_rand:
      D = |C X_rand - x|, x = X_rand - A D (eqs 2.7, 2.8);
    * p < 0.5 and |A| < 1, encircle the best whale X*: D = |C X* - x|, x = X* - A D
      (eqs 2.1, 2.2);
    * p >= 0.5, spiral toward X*: x = |X* - x| e^{b l} cos(2 pi l) + X* (eqs 2.5, 2.6).

    Positions are always replaced (no greedy step). One evaluation per whale per iteration:
    T = ceil((max_evals - N) / N).

    Options:

    b : float, default 1.0
        Shape of the logarithmic spiral (eq 2.5).
    spiral_l : "paper" (default) or "code"
        l ~ U(-1, 1) as the paper says, or as in Mirjalili's code l = (a2 - 1) rand + 1 with
        a2 falling linearly from -1 to -2.

    Departures from the text: A, C, p and l are scalars per whale and X_rand one whale per
    whale, as in the authors' code (the paper writes A and C as vectors, which makes the
    |A| >= 1 test ambiguous); X* is the best point found so far; points leaving the box are
    clipped.
    """

    name = "woa"
    summary = (
        "Whale Optimization Algorithm (Mirjalili & Lewis 2016): encircling, random search, "
        "spiral bubble-net"
    )
    reference = (
        "S. Mirjalili, A. Lewis, The Whale Optimization Algorithm, Advances in Engineering "
        "Software 95:51-67, 2016"
    )
    defaults = {"b": 1.0, "spiral_l": "paper"}

    def _check_options(self) -> None:
        self._check_number("b")
        self._check_choice("spiral_l", ("paper", "code"))

    def _search(self) -> Generator[np.ndarray, tuple[np.ndarray, np.ndarray], None]:
        n = self.pop_size
        X, F = yield self._uniform(n)
        best = int(F.argmin())
        X_star, f_star = X[best], F[best]
        for t in range(1, self.max_iter + 1):
            self.nit = t
            a = 2 - 2 * t / self.max_iter
            A = 2 * a * self.rng.random((n, 1)) - a  # eq 2.3
            C = 2 * self.rng.random((n, 1))  # eq 2.4
            p = self.rng.random((n, 1))  # eq 2.6
            if self.spiral_l == "paper":
                l = self.rng.uniform(-1.0, 1.0, (n, 1))
            else:
                a2 = -1 - t / self.max_iter
                l = (a2 - 1) * self.rng.random((n, 1)) + 1
            X_rand = X[self.rng.integers(n, size=n)]

            # |A| >= 1: around a random whale (eqs 2.7, 2.8); else around X* (eqs 2.1, 2.2).
            reference = np.where(np.abs(A) >= 1, X_rand, X_star)
            encircle = reference - A * np.abs(C * reference - X)
            D_star = np.abs(X_star - X)  # D' of eq 2.5
            spiral = D_star * np.exp(self.b * l) * np.cos(2 * math.pi * l) + X_star  # eq 2.5
            X, F = yield np.where(p < 0.5, encircle, spiral)

            best = int(F.argmin())
            if F[best] < f_star:
                X_star, f_star = X[best], F[best]
