"""The public entry points: ``ALGORITHMS``, ``make`` and ``minimize``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import Bounds, OptimizeResult

from .base import Optimizer, real_value
from .gwo import GWO
from .izoa import IZOA
from .pso import PSO
from .random_search import RandomSearch
from .woa import WOA
from .zoa import ZOA

#: Method name -> optimiser class.
ALGORITHMS: dict[str, type[Optimizer]] = {
    cls.name: cls for cls in (IZOA, ZOA, PSO, GWO, WOA, RandomSearch)
}


def _algorithm(method: Any) -> type[Optimizer]:
    key = method.lower() if isinstance(method, str) else method
    if key not in ALGORITHMS:
        raise ValueError(
            f"unknown method {method!r}; valid methods are: {', '.join(sorted(ALGORITHMS))}"
        )
    return ALGORITHMS[key]


def make(
    method: str,
    bounds: Sequence[Sequence[float]] | np.ndarray | Bounds,
    *,
    max_evals: int,
    pop_size: int = 30,
    seed: int | np.random.Generator | None = None,
    **options: Any,
) -> Optimizer:
    """An ask/tell optimiser: ``ask()`` -> (k, d) points, ``tell(values)``, ``done``,
    ``result()``.

    ``method`` is a key of ``ALGORITHMS`` (case-insensitive); ``options`` are the method's own
    (see ``ALGORITHMS[method].defaults``).
    """
    cls = _algorithm(method)
    return cls(bounds, max_evals=max_evals, pop_size=pop_size, seed=seed, **options)


#: scipy.optimize.minimize's arguments that have no meaning here, and what to do instead
_SCIPY_ONLY = {
    "args": "bind extra arguments with a lambda or functools.partial",
    "x0": "a population method starts from points drawn in the bounds (seed= fixes them)",
    "jac": "the methods here use no gradients",
    "tol": "a run stops when its max_evals are used, or when the callback returns True",
}


def minimize(
    fun: Callable[..., Any],
    bounds: Sequence[Sequence[float]] | np.ndarray | Bounds,
    method: str = "izoa",
    *,
    max_evals: int,
    pop_size: int = 30,
    seed: int | np.random.Generator | None = None,
    vectorized: bool = False,
    callback: Callable[[OptimizeResult], Any] | None = None,
    **options: Any,
) -> OptimizeResult:
    """Minimise ``fun`` over the box ``bounds`` with exactly ``max_evals`` evaluations.

    Parameters
    ----------
    fun : callable
        ``fun(x)`` with x of shape (d,) returning a real number; with ``vectorized=True``,
        ``fun(X)`` with X of shape (k, d), one point per row as :meth:`ask` gives them,
        returning k values. (``scipy.optimize.differential_evolution(vectorized=True)`` passes
        points as columns, (d, k): wrap such a function, e.g. ``scipy.optimize.rosen``, as
        ``lambda X: rosen(X.T)``. When k = d a wrong orientation cannot be detected.) NaN
        counts as +inf; a value that is not a real number raises ``TypeError``.
    bounds : sequence of (low, high) pairs, array (d, 2) or ``scipy.optimize.Bounds``
    method : str
        One of ``ALGORITHMS``: "izoa", "zoa", "pso", "gwo", "woa", "random".
    max_evals, pop_size, seed, **options
        As for :func:`make`.
    callback : callable, optional
        Called after every batch of evaluations with an ``OptimizeResult`` of the state so
        far; returning a true value (as ``scipy.optimize.differential_evolution``'s callback)
        or raising ``StopIteration`` stops the run (``success`` False).

    Returns
    -------
    scipy.optimize.OptimizeResult
        x, fun, nfev, nit, success, message, history (array (k, 2) of (evaluations used,
        best-so-far value) at every improvement and at the end), method, nan_count, max_evals.
    """
    if not callable(fun):
        raise TypeError(f"fun must be callable, got {type(fun).__name__}")
    for name, instead in _SCIPY_ONLY.items():
        if name in options:
            raise TypeError(f"minimize() does not take {name!r} (scipy.optimize.minimize's); "
                            f"{instead}")
    optimizer = make(method, bounds, max_evals=max_evals, pop_size=pop_size, seed=seed, **options)
    while not optimizer.done:
        X = optimizer.ask()
        if vectorized:
            values = fun(X)
            count = np.size(values)  # (tell checks the values themselves)
            if count != len(X):
                raise ValueError(
                    f"with vectorized=True, fun(X) must return one value per row of X: got "
                    f"{count} values for X of shape {X.shape} (for a function of one point, "
                    "leave vectorized=False)")
        else:
            values = [real_value(fun(x), i) for i, x in enumerate(X)]
        optimizer.tell(values)
        if callback is not None:
            try:
                stop = bool(callback(optimizer.result()))
            except StopIteration:
                stop = True
            if stop and not optimizer.done:
                result = optimizer.result()
                result.success = False
                result.message = f"Stopped by the callback after {result.nfev} evaluations."
                return result
    return optimizer.result()
