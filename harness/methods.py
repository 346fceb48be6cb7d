"""The methods a study can compare: one registry, one small interface, one evaluation log.

Every method is a :class:`Method` entry: a name, a one-line summary, where it comes from
(``source``: ``"package"``, ``"extra: <name>"`` or ``"user"``), the packages it needs, its
option defaults with a check, the options it resolves to (part of each run's configuration, so
that a changed default is a changed run), and :meth:`Method.run`, which spends a run's budget on
a problem through an :class:`EvaluationLog` and returns the method's own recommended point.

The entries:

- the package's metaheuristics (``metaheuristics.ALGORITHMS``), driven through ask/tell;
- ``ppo``, Stable-Baselines3 PPO used as a black-box optimiser (:mod:`harness.ppo`);
- ``ppo-admittance`` and ``sac-admittance``, PPO and SAC learning a variable admittance on
  ``ExoAdmittance-v0`` with the budget counted in walks (:mod:`harness.rl_admittance`); they
  train on the problem's scenarios, so they are given the built problem (``needs_problem``);
- the library optimisers practitioners use, adapters over the libraries themselves
  (:mod:`harness.baselines`): ``cmaes`` (pycma), ``de`` and ``nelder-mead`` (scipy), ``bo``
  (Optuna), ``ngopt`` (Nevergrad);
- your own optimiser, named by its import path ``"package.module:Name"`` in a study's
  ``methods``: an ask/tell class or a ``minimize``-style function (:class:`UserClass`,
  :class:`UserFunction`, described in ``docs/methods.md``); the hash of its module's source is
  part of the run configuration (:meth:`Method.code`), so edited code is run again;
- study-defined variants, ``[method.<name>]`` tables of a study file: a registered method under
  other options (:class:`Variant`).

The :class:`EvaluationLog` is the harness's own account of a run: it counts the evaluations (and
refuses one beyond the budget), keeps the best point (and the incumbent wherever it changed), and
records every value, so that the best-so-far curve, the evaluations to a target and the final
best are computed the same way for every method rather than taken from each optimiser's own
bookkeeping.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness import usercode
from harness.text import first_line

#: The command that installs an extra, for the messages that name one.
INSTALL = 'pip install "exo-admittance-toolkit[{extra}]"'


class BudgetExceeded(RuntimeError):
    """A method asked for more evaluations than its budget: the run is invalid, not truncated."""


class BudgetSpent(Exception):
    """Raised by :meth:`EvaluationLog.spend` (the objective handed to a library or to a
    ``minimize``-style function) once the budget is spent: the way to stop a library that has
    no ask/tell loop exactly at the budget. The method catches it; the run is complete."""


class MethodError(ValueError):
    """An unknown method or an option it does not have; the message lists the valid choices."""


class MissingPackage(MethodError):
    """A method (or problem) needs an optional package that is not installed; the message names
    the extra that installs it."""


def missing_packages(packages: Mapping[str, str]) -> dict[str, str]:
    """The packages of ``packages`` (import name -> extra) that cannot be imported here."""
    out = {}
    for module, extra in packages.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):  # (a parent package missing, or set to None)
            found = False
        if not found or (module in sys.modules and sys.modules[module] is None):
            out[module] = extra
    return out


def missing_message(what: str, missing: Mapping[str, str]) -> str:
    """``what`` needs the ``missing`` packages: which, and the command that installs them."""
    extras = sorted(set(missing.values()))
    commands = " or ".join(INSTALL.format(extra=e) for e in extras)
    return (f"{what} needs {', '.join(map(repr, missing))}, not installed here; "
            f"install with: {commands}")


# --------------------------------------------------------------------------------------------
# The interface


class Method:
    """A method of the registry. Subclasses set the attributes and implement :meth:`run`.

    ``uses_population``: whether the study's ``pop_size`` is the method's population (then a
    budget below it is refused). ``packages``: import name -> the extra that installs it.
    ``needs_problem``: whether :meth:`run` needs the built problem
    (:class:`harness.problems.Problem`), not only its box: it is then called with
    ``problem=`` as a keyword (a method that simulates the task itself, as the RL methods do).
    ``answers_with_a_point``: whether its answer is a point of the box (a constant admittance on
    the exoskeleton), so that it cannot beat the problem's best-known J*; a learned policy's
    answer is not, and can.
    """

    name: str = ""
    summary: str = ""
    source: str = "package"
    packages: Mapping[str, str] = {}
    uses_population: bool = False
    needs_problem: bool = False
    answers_with_a_point: bool = True

    def defaults(self) -> dict[str, Any]:
        return {}

    def check(self, options: Mapping[str, Any], pop_size: int) -> None:
        """Raise :class:`MethodError` if the method rejects ``options``, before any run."""
        _check_known(self.name, options, self.defaults())

    def resolved(self, options: Mapping[str, Any], pop_size: int) -> dict[str, Any]:
        """Every option the method runs with: ``options`` over the defaults (normalised)."""
        return _plain({**self.defaults(), **options})

    def code(self) -> str | None:
        """The identity of code that is not the toolkit's (a user's optimiser), else None."""
        return None

    def missing(self) -> dict[str, str]:
        return missing_packages(self.packages)

    def run(self, log: EvaluationLog, bounds: np.ndarray, *, pop_size: int, seed: int,
            options: Mapping[str, Any]) -> np.ndarray | None:
        """Spend ``log.budget`` evaluations of ``log`` on ``bounds``; return the method's
        recommended point (1-D, in the problem's coordinates) or None for the log's best."""
        raise NotImplementedError


def _check_known(name: str, options: Mapping[str, Any], defaults: Mapping[str, Any]) -> None:
    for key in options:
        if key not in defaults:
            valid = ", ".join(defaults) or "none"
            raise MethodError(f"method {name!r}: unknown option {key!r}; valid options: {valid}")


class Metaheuristic(Method):
    """A class of ``metaheuristics.ALGORITHMS`` (or any ``metaheuristics.Optimizer``
    subclass), driven through ask/tell; it validates its own options when constructed."""

    uses_population = True

    def __init__(self, cls: type, *, name: str | None = None, source: str = "package"):
        self.cls = cls
        self.name = name or cls.name
        self.source = source
        self.summary = first_line(getattr(cls, "summary", "") or (cls.__doc__ or ""))

    def defaults(self) -> dict[str, Any]:
        return dict(getattr(self.cls, "defaults", {}))

    def _make(self, options, pop_size):
        try:  # constructing an optimiser is cheap and is where it validates its options
            return self.cls([(0.0, 1.0), (0.0, 1.0)], max_evals=pop_size, pop_size=pop_size,
                            seed=0, **options)
        except (TypeError, ValueError) as exc:
            raise MethodError(f"method {self.name!r}: {exc}") from exc

    def check(self, options, pop_size):
        self._make(options, pop_size)

    def resolved(self, options, pop_size):
        return _plain(self._make(options, pop_size).options)

    def run(self, log, bounds, *, pop_size, seed, options):
        optimiser = self.cls(bounds, max_evals=log.budget, pop_size=pop_size, seed=seed,
                             **options)
        while not optimiser.done:
            X = optimiser.ask()
            if len(X) == 0:
                raise RuntimeError(f"{self.name} asked for no points while not done")
            optimiser.tell(log(X))
        result = optimiser.result()
        if int(result.nfev) != log.evaluations:
            raise RuntimeError(f"{self.name} reports nfev={result.nfev} but the harness "
                               f"counted {log.evaluations}")
        return None if result.x is None else np.asarray(result.x, dtype=float)


class Adapter(Method):
    """A method written as three functions of a module imported only when used:
    ``defaults(name)``, ``check(name, settings)`` (raises ValueError naming the option) and
    ``run(name, log, bounds, *, seed, options)``. The library
    adapters of :mod:`harness.baselines` and PPO are these."""

    def __init__(self, name: str, summary: str, module: str, *, source: str = "package",
                 packages: Mapping[str, str] | None = None):
        self.name, self.summary, self.source = name, summary, source
        self.module = module  # holds defaults(name), check(name, settings), run(name, ...)
        self.packages = dict(packages or {})

    def _module(self):
        return importlib.import_module(self.module)

    def defaults(self):
        return dict(self._module().defaults(self.name))

    def check(self, options, pop_size):
        _check_known(self.name, options, self.defaults())
        try:
            self._module().check(self.name, {**self.defaults(), **options})
        except (TypeError, ValueError) as exc:
            if isinstance(exc, MethodError):
                raise
            text = str(exc)
            prefix = f"method {self.name!r}: "
            raise MethodError(text if text.startswith(prefix) else prefix + text) from exc

    def run(self, log, bounds, *, pop_size, seed, options):
        return self._module().run(self.name, log, np.asarray(bounds, dtype=float),
                                  seed=seed, options={**self.defaults(), **options})


# --------------------------------------------------------------------------------------------
# Your own optimiser


def load_object(path: str) -> Any:
    """The object a user method's path names (:func:`harness.usercode.load`)."""
    try:
        return usercode.load(path)
    except ValueError as exc:
        raise MethodError(f"method {path!r}: a user method is named 'package.module:Name'") \
            from exc


class UserClass(Metaheuristic):
    """Your ask/tell optimiser: a class built as ``Cls(bounds, max_evals=, pop_size=, seed=,
    **options)`` with ``ask() -> (k, d) array``, ``tell(values)`` and ``done``, and optionally
    ``result().x`` (its recommendation) and ``defaults`` (its options). A batch asked beyond
    the budget is evaluated up to the budget and the run ends there."""

    def __init__(self, path: str, cls: type):
        super().__init__(cls, name=path, source="user")
        self.path = path
        self.summary = self.summary or f"user ask/tell class {cls.__qualname__}"

    def _make(self, options, pop_size):
        optimiser = super()._make(options, pop_size)
        for attr in ("ask", "tell", "done"):
            if not hasattr(optimiser, attr):
                raise MethodError(f"method {self.name!r}: an ask/tell class needs ask(), "
                                  f"tell(values) and done; it has no {attr!r}")
        return optimiser

    def resolved(self, options, pop_size):
        optimiser = self._make(options, pop_size)
        return _plain(getattr(optimiser, "options", {**self.defaults(), **options}))

    def code(self):
        return usercode.identity(self.cls)

    def run(self, log, bounds, *, pop_size, seed, options):
        cls = load_object(self.path)
        optimiser = cls(bounds, max_evals=log.budget, pop_size=pop_size, seed=seed, **options)
        while not optimiser.done and log.evaluations < log.budget:
            X = np.atleast_2d(np.asarray(optimiser.ask(), dtype=float))
            if len(X) == 0:
                raise RuntimeError(f"{self.name} asked for no points while not done")
            left = log.budget - log.evaluations
            if len(X) > left:  # the budget ends inside this batch: evaluate what it pays for
                log(X[:left])
                break
            optimiser.tell(log(X))
        result = getattr(optimiser, "result", None)
        x = getattr(result(), "x", None) if callable(result) else None
        return None if x is None else np.asarray(x, dtype=float).reshape(-1)


class UserFunction(Method):
    """Your ``minimize``-style optimiser: ``fn(f, bounds, max_evals, seed, **options)``.

    ``f`` takes one point (shape (d,)) and returns a float, or a batch (k, d) and returns k
    values; it raises :class:`BudgetSpent` once ``max_evals`` are used (a batch that goes
    beyond is evaluated up to the budget first), which ends the run. ``bounds`` is a (d, 2)
    array, ``seed`` an int. ``fn`` returns its recommended point (or an object with ``.x``,
    such as an ``OptimizeResult``), or None for the best point evaluated. Its options are its
    keyword parameters after the four, with their defaults."""

    source = "user"
    _FIXED = ("f", "bounds", "max_evals", "seed")

    def __init__(self, path: str, fn: Callable):
        self.path = path
        self.fn = fn
        self.name = path
        self.summary = (first_line(fn.__doc__ or "")
                        or f"user minimize-style function {fn.__qualname__}")
        try:
            self._params = list(inspect.signature(fn).parameters.values())
        except (TypeError, ValueError):
            self._params = []

    def defaults(self):
        return {p.name: p.default for p in self._params[len(self._FIXED):]
                if p.default is not p.empty and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}

    def check(self, options, pop_size):
        if len([p for p in self._params if p.kind in (p.POSITIONAL_ONLY,
                                                      p.POSITIONAL_OR_KEYWORD)]) < 4 \
                and not any(p.kind == p.VAR_POSITIONAL for p in self._params):
            raise MethodError(f"method {self.name!r}: a minimize-style function takes "
                              f"(f, bounds, max_evals, seed, **options)")
        if not any(p.kind == p.VAR_KEYWORD for p in self._params):
            _check_known(self.name, options, self.defaults())

    def code(self):
        return usercode.identity(self.fn)

    def run(self, log, bounds, *, pop_size, seed, options):
        fn = load_object(self.path)
        try:
            out = fn(log.spend, np.array(bounds, dtype=float), log.budget, seed, **options)
        except BudgetSpent:
            return None
        x = getattr(out, "x", out)
        return None if x is None else np.asarray(x, dtype=float).reshape(-1)


class Variant(Method):
    """A study's ``[method.<name>]`` table: the method ``base`` under the options of the
    table (they are its options, not merged over ``[options.<base>]``)."""

    def __init__(self, name: str, base: Method, options: Mapping[str, Any]):
        self.name, self.base, self.options = name, base, dict(options)
        self.summary = f"{self.base.name} with {_plain(self.options)}"
        self.source = "study"
        self.packages = self.base.packages
        self.uses_population = self.base.uses_population
        self.needs_problem = self.base.needs_problem
        self.answers_with_a_point = self.base.answers_with_a_point

    def defaults(self):
        return self.base.defaults()

    def check(self, options, pop_size):
        self.base.check({**self.options, **options}, pop_size)

    def resolved(self, options, pop_size):
        return self.base.resolved({**self.options, **options}, pop_size)

    def code(self):
        return self.base.code()

    def run(self, log, bounds, *, pop_size, seed, options, **extra):
        return self.base.run(log, bounds, pop_size=pop_size, seed=seed,
                             options={**self.options, **options}, **extra)


class RLAdmittance(Method):
    """An RL method of :mod:`harness.rl_admittance` (imported only when used): it learns a
    policy on the problem's own scenarios, charging the log for the walks it simulates, and
    reports its policy's J to the log; the log's best is its answer (:meth:`run` returns
    None). Its resolved options include the shipped hyperparameter file's settings."""

    source = "extra: rl"
    packages = {"torch": "rl", "stable_baselines3": "rl", "yaml": "rl"}
    needs_problem = True
    answers_with_a_point = False  # a policy that varies the admittance: J* is no bound for it

    def __init__(self, name: str):
        from harness import rl_admittance

        self.name, self.summary = name, rl_admittance.SUMMARIES[name]

    def defaults(self):
        from harness import rl_admittance

        return dict(rl_admittance.DEFAULTS)

    def check(self, options, pop_size):
        from harness import rl_admittance

        rl_admittance.check_options(self.name, dict(options))

    def resolved(self, options, pop_size):
        from harness import rl_admittance

        return _plain(rl_admittance.resolved_options(self.name, dict(options)))

    def run(self, log, bounds, *, pop_size, seed, options, problem):
        from harness import rl_admittance

        rl_admittance.optimise(self.name, problem, log, seed=seed, options=dict(options),
                               pop_size=pop_size)
        return None


# --------------------------------------------------------------------------------------------
# The registry

def _library_entries() -> list[Method]:
    rl = {"torch": "rl", "stable_baselines3": "rl"}
    return [
        Adapter("ppo", "PPO (Stable-Baselines3) as a black-box optimiser: one-step episodes, "
                "reward -f", "harness.ppo", source="extra: rl", packages=rl),
        Adapter("cmaes", "CMA-ES (pycma) in the normalised box, with IPOP restarts",
                "harness.baselines", source="extra: baselines", packages={"cma": "baselines"}),
        Adapter("de", "Differential evolution (scipy.optimize.differential_evolution), "
                "restarted until the budget is spent", "harness.baselines"),
        Adapter("nelder-mead", "Nelder-Mead simplex (scipy.optimize.minimize) with restarts "
                "from random points", "harness.baselines"),
        Adapter("bo", "Bayesian optimisation (Optuna's TPE sampler, multivariate)",
                "harness.baselines", source="extra: baselines",
                packages={"optuna": "baselines"}),
        Adapter("ngopt", "Nevergrad's NGOpt, its recommended default optimiser",
                "harness.baselines", source="extra: baselines",
                packages={"nevergrad": "baselines"}),
        RLAdmittance("ppo-admittance"),
        RLAdmittance("sac-admittance"),
    ]


@functools.lru_cache(maxsize=1)
def registered() -> dict[str, Method]:
    """Every method of the toolkit, by name: the package's metaheuristics, then PPO, the
    library adapters and the RL admittance methods."""
    import metaheuristics

    entries: list[Method] = [Metaheuristic(cls) for cls in metaheuristics.ALGORITHMS.values()]
    return {m.name: m for m in entries + _library_entries()}


def is_user_path(name: Any) -> bool:
    return isinstance(name, str) and ":" in name


def canonical(name: Any) -> Any:
    """A registered method's name as registered (names are case-insensitive: "PSO" is pso);
    anything else as it is."""
    if not isinstance(name, str) or is_user_path(name):
        return name
    return {n.lower(): n for n in registered()}.get(name.lower(), name)


def get(name: str, variants: Mapping[str, Mapping[str, Any]] | None = None) -> Method:
    """The entry of ``name``: a registered method, a study's variant (``variants``: name ->
    its ``[method.<name>]`` table) or a user's ``package.module:Name``."""
    variants = variants or {}
    if name in variants:
        table = dict(variants[name])
        base = table.pop("method")
        return Variant(name, get(base), table)
    methods = registered()
    if canonical(name) in methods:
        return methods[canonical(name)]
    if is_user_path(name):
        return user_method(name)
    raise MethodError(f"unknown method {name!r}; valid choices: {', '.join(methods)}, "
                      "a study's [method.<name>] variant, or your own 'package.module:Name'")


def policy_methods(names, variants: Mapping[str, Mapping[str, Any]] | None = None) -> set[str]:
    """Those of ``names`` whose answer is not a point of the box (a learned policy, whose J
    the best constant's J* does not bound). A name that cannot be resolved here (a user's
    method not importable now) counts as answering with a point, as user methods do; a
    user's ``package.module:Name`` is not imported for it."""
    out = set()
    for name in names:
        if is_user_path(name) and name not in (variants or {}):
            continue  # (a user's method answers with a point)
        try:
            entry = get(name, variants)
        except MethodError:
            continue
        if not entry.answers_with_a_point:
            out.add(name)
    return out


def user_method(path: str) -> Method:
    """The entry of your optimiser ``package.module:Name``: a class is an ask/tell optimiser,
    a function a ``minimize``-style one."""
    try:
        obj = load_object(path)
    except MethodError:
        raise
    except Exception as exc:  # ImportError, AttributeError, or the module's own error
        raise MethodError(f"method {path!r} cannot be imported ({type(exc).__name__}: {exc}); "
                          "the module must be importable from where the study runs (on "
                          "sys.path or PYTHONPATH)") from None
    if inspect.isclass(obj):
        return UserClass(path, obj)
    if callable(obj):
        return UserFunction(path, obj)
    raise MethodError(f"method {path!r} is neither an ask/tell class nor a function")


def available() -> dict[str, str]:
    """Method name -> one-line summary with its source, for ``harness list``."""
    out = {name: f"{m.summary} [{m.source}]" for name, m in registered().items()}
    out["package.module:Name"] = ("your own optimiser: an ask/tell class or a minimize-style "
                                  "function (docs/methods.md) [user]")
    return out


def check_options(method: str, options: Mapping[str, Any], pop_size: int) -> None:
    """Raise MethodError if ``method`` is unknown or rejects ``options``, before any run starts."""
    get(method).check(dict(options), pop_size)


def resolved_options(method: str, options: Mapping[str, Any], pop_size: int) -> dict[str, Any]:
    """Every option ``method`` will run with: the given ones over the method's defaults (after
    its own normalisation). Part of a run's configuration, so that a changed default is a changed
    run, not a stored result silently reused."""
    return get(method).resolved(dict(options), pop_size)


def _plain(value: Any) -> Any:
    """JSON-ready copy: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


@dataclass
class EvaluationLog:
    """Every evaluation of one run, in order, with the budget enforced; and the run's
    incumbent (its best point so far) wherever it changed."""

    evaluate: Any
    budget: int

    def __post_init__(self) -> None:
        self._values: list[np.ndarray] = []
        # the values of single points not yet in _values: a library that asks one point at a
        # time (scipy's Nelder-Mead) would otherwise pay for a one-element array per evaluation
        self._singles: list[float] = []
        self.evaluations = 0
        self.best = np.inf
        self.best_x: np.ndarray | None = None
        self._improved_at: list[int] = []  # evaluation numbers (1-based) that set a new best
        self._improved_x: list[np.ndarray] = []  # the points they evaluated

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if len(X) == 1:
            return np.array([self._one(X[0])])
        if len(X) == 0:
            raise ValueError("asked to evaluate no points")
        self._keep_singles()
        if self.evaluations + len(X) > self.budget:
            raise BudgetExceeded(
                f"asked for {len(X)} evaluations with {self.budget - self.evaluations} left "
                f"of a budget of {self.budget}"
            )
        y = np.asarray(self.evaluate(X), dtype=float).reshape(-1)
        if y.shape[0] != X.shape[0]:
            raise ValueError(f"objective returned {y.shape[0]} values for {X.shape[0]} points")
        ranked = np.where(np.isnan(y), np.inf, y)  # NaN ranks as the worst, as in the methods
        # the evaluations of this batch that beat everything before them (the very first
        # evaluation always sets the incumbent, even at inf)
        before = np.minimum.accumulate(np.concatenate([[self.best], ranked[:-1]]))
        better = np.flatnonzero(ranked < before)
        if self.best_x is None and (better.size == 0 or better[0] != 0):
            better = np.concatenate([[0], better])
        for j in better.tolist():
            self._improved_at.append(self.evaluations + j + 1)
            self._improved_x.append(X[j].copy())
        if better.size:
            self.best, self.best_x = float(ranked[better[-1]]), X[better[-1]].copy()
        self.evaluations += len(X)
        self._values.append(y)
        return y

    def _one(self, x: np.ndarray) -> float:
        """Evaluate the one point ``x`` (d,) and return its value: the bookkeeping of
        :meth:`__call__` for a batch of one, in plain Python floats (the per-point path of a
        library that asks one point at a time)."""
        if self.evaluations >= self.budget:
            raise BudgetExceeded(f"asked for 1 evaluation with none left of a budget of "
                                 f"{self.budget}")
        y = np.asarray(self.evaluate(x[None, :]), dtype=float)
        if y.size != 1:
            raise ValueError(f"objective returned {y.size} values for 1 point")
        value = y.item()
        ranked = math.inf if math.isnan(value) else value  # NaN ranks as the worst
        self.evaluations += 1
        if ranked < self.best or self.best_x is None:  # (the first evaluation always sets it)
            self.best, self.best_x = ranked, x.copy()
            self._improved_at.append(self.evaluations)
            self._improved_x.append(x.copy())
        self._singles.append(value)
        return value

    def _keep_singles(self) -> None:
        """Move the values of :meth:`_one` into ``_values``, in order, as one array."""
        if self._singles:
            self._values.append(np.array(self._singles))
            self._singles = []

    def incumbents(self, evaluations) -> np.ndarray:
        """The incumbent after each of the evaluation counts ``evaluations`` (each from 1 to
        :attr:`evaluations`): the point of :meth:`best_so_far` there, one row each."""
        at = np.asarray(evaluations).reshape(-1)
        if at.size and (at.dtype.kind not in "iu" or at.min() < 1 or at.max() > self.evaluations):
            raise ValueError(f"evaluation counts must be integers in 1..{self.evaluations}, "
                             f"got {at}")
        if not self._improved_x:  # nothing evaluated: no point, of no known dimension
            return np.empty((0, 0))
        points = np.asarray(self._improved_x)
        if at.size == 0:
            return points[:0]
        return points[np.searchsorted(self._improved_at, at, side="right") - 1]

    def best_so_far(self) -> np.ndarray:
        """Best value after each evaluation (length = evaluations; NaN treated as +inf)."""
        self._keep_singles()
        if not self._values:
            return np.empty(0)
        values = np.concatenate(self._values)
        return np.minimum.accumulate(np.where(np.isnan(values), np.inf, values))

    def spend(self, X: np.ndarray) -> np.ndarray | float:
        """The objective as a library calls it: one point (d,) gives a float, a batch (k, d)
        k values, NaN as +inf. Once the budget is spent it raises :class:`BudgetSpent`, after
        evaluating the part of a batch that the budget still pays for: how an optimiser
        without an ask/tell loop is stopped exactly at the budget."""
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:  # (the common case of a per-point library, kept short)
            if self.evaluations >= self.budget:
                raise BudgetSpent(f"the budget of {self.budget} evaluations is spent")
            value = self._one(X)
            return math.inf if math.isnan(value) else value
        batch = np.atleast_2d(X)
        left = self.budget - self.evaluations
        if left < len(batch):
            if left > 0:
                self(batch[:left])
            raise BudgetSpent(f"the budget of {self.budget} evaluations is spent")
        y = self(batch)
        y = np.where(np.isnan(y), np.inf, y)
        return float(y[0]) if X.ndim == 1 else y

    # --- methods that are charged for simulation rather than shown points (RL) --------------
    #: The held-out value of the best :meth:`report` (None: no report gave one).
    best_held_out = None

    def charge(self, n: int) -> None:
        """Count ``n`` evaluations the method spent outside :meth:`__call__` (the training walks
        of an RL method, :mod:`harness.rl_admittance`), refusing any beyond the budget, as
        :meth:`__call__` does. They show the method no value: their entries in the trace are
        +inf until a :meth:`report` says what the method's answer is worth."""
        if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
            raise ValueError(f"charge() takes a positive number of evaluations, got {n!r}")
        if self.evaluations + n > self.budget:
            raise BudgetExceeded(f"charged {n} evaluations with {self.budget - self.evaluations} "
                                 f"left of a budget of {self.budget}")
        self._keep_singles()
        self._values.append(np.full(int(n), np.inf))
        self.evaluations += int(n)

    def report(self, value: float, x, held_out: float | None = None) -> None:
        """The method's answer after the evaluations so far is worth ``value`` (computed by the
        method outside the budget: an RL policy's deterministic episodes). It enters the trace
        as the value of the last evaluation (the lower of the two), so that the best-so-far
        curve and the final best treat it as an evaluation; ``x`` is what the record stores as
        its point (an RL policy's mean parameters) and ``held_out`` its value on held-out
        scenarios, kept with the best report as :attr:`best_held_out`."""
        if self.evaluations == 0:
            raise ValueError("report() needs at least one evaluation counted before it")
        v = float(value)
        v = np.inf if np.isnan(v) else v
        self._keep_singles()
        last = self._values[-1]
        if v < last[-1]:
            self._values[-1] = last = last.copy()
            last[-1] = v
        if v < self.best or self.best_x is None:
            self.best, self.best_x = v, np.asarray(x, dtype=float).copy()
            self._improved_at.append(self.evaluations)
            self._improved_x.append(self.best_x.copy())
            self.best_held_out = None if held_out is None else float(held_out)


def run(method: str, log: EvaluationLog, bounds: np.ndarray, *, pop_size: int, seed: int,
        options: Mapping[str, Any], problem: Any = None) -> np.ndarray | None:
    """Run ``method`` over ``bounds`` until it has spent ``log.budget`` evaluations through
    ``log``; return its recommended point (None: the log's best point). ``problem``, the built
    problem of ``bounds``, is handed to a method that needs it (``Method.needs_problem``).

    The caller owns the log, so a run that raises still tells how many evaluations it had used.
    A method that stops short is not an error here: the count is stored and the report refuses
    to compare such a run (see :func:`harness.stats.split_runs`).
    """
    entry = get(method)
    extra = {}
    if entry.needs_problem:
        if problem is None:
            raise MethodError(f"method {method!r} trains on the problem itself; it needs the "
                              "built problem (run(..., problem=))")
        extra["problem"] = problem
    x = entry.run(log, np.asarray(bounds, dtype=float), pop_size=pop_size, seed=seed,
                  options=dict(options), **extra)
    if x is not None:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (len(bounds),):
            raise RuntimeError(f"{method} recommended a point of shape {x.shape}; expected "
                               f"({len(bounds)},)")
    return x
