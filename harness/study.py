"""Study files: what is compared, on what, how often and with how many evaluations.

A study is a TOML file in ``harness/studies/`` (referred to by its stem, e.g. ``default``) or any
path. Its fields, the budget sweeps, ``pop_size = "auto"`` and the checks made before anything
runs are documented once, in ``docs/harness.md`` ("A study file"). :func:`load` reads and checks a
file (:func:`from_dict` a dict of its fields), :func:`override` applies the command line's flags
and :func:`run_config` gives each run the configuration it is stored under; a study that cannot
be run as written is a :class:`StudyError` naming the field and the valid choices.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from harness import methods as methods_mod
from harness import problems as problems_mod
from harness import provenance, seeding
from metaheuristics.base import is_finite_real

STUDIES_DIR = Path(__file__).parent / "studies"

REQUIRED = ("methods", "problems", "runs", "budget")
OPTIONAL = ("description", "seed", "pop_size", "reference", "budgets", "options", "problem",
            "method", "checkpoints_per_decade", "paper_table2", "ties_at_target",
            "run_timeout_s", "budget_sweep")
#: Fields renamed since study files and results folders were written: old name -> new. A study
#: file or a folder's study.json with the old name is read as if it had the new one.
RENAMED_FIELDS = {"seed_table2": "paper_table2"}
DEFAULT_SEED = 2025
DEFAULT_POP = 30
DEFAULT_REFERENCE = "izoa"
#: Sanity limits: a study beyond them is refused before it is planned (the shipped ones use
#: well under a thousandth of either).
MAX_RUNS = 1_000_000
MAX_EVALUATIONS = 10**12
AUTO_POP = "auto"
AUTO_POP_RANGE = (4, 30)


def default_reference(methods) -> str | None:
    """The reference of a study that names none (or, read back, one it did not run): IZOA, the
    paper's method, if it is among ``methods``, else the first of them (None: no methods)."""
    methods = list(methods)
    return DEFAULT_REFERENCE if DEFAULT_REFERENCE in methods else next(iter(methods), None)


def auto_pop_size(budget: int) -> int:
    """The population ``pop_size = "auto"`` gives a run of ``budget`` evaluations:
    round(sqrt(budget)) clipped to AUTO_POP_RANGE, and never above the budget."""
    low, high = AUTO_POP_RANGE
    return int(min(budget, max(low, min(high, round(math.sqrt(budget))))))


def budget_of_cell(name: str) -> int | None:
    """The budget a cell name ``<problem>@<budget>`` carries (None for a plain name)."""
    base, at, budget = name.rpartition("@")
    return int(budget) if at and base and budget.isdigit() and int(budget) >= 1 else None


def base_problem(name: str) -> str:
    """The problem a cell ``<problem>@<budget>`` runs (the name itself if it is no cell)."""
    return name.rpartition("@")[0] if budget_of_cell(name) is not None else name


class StudyError(ValueError):
    """A study that cannot be run as written; the message names the field and the valid choices."""


@dataclass(frozen=True)
class Study:
    """A checked study. ``problems`` are resolved specs, in the order the file lists them."""

    name: str
    methods: tuple[str, ...]
    problems: tuple[problems_mod.ProblemSpec, ...]
    runs: int
    budget: int
    seed: int = DEFAULT_SEED
    pop_size: int | str = DEFAULT_POP  # or AUTO_POP: per cell, auto_pop_size(budget)
    reference: str | None = None  # None: izoa if the study runs it, else its first method
    description: str = ""
    budgets: dict[str, int] = field(default_factory=dict)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    custom_problems: dict[str, dict[str, Any]] = field(default_factory=dict)
    custom_methods: dict[str, dict[str, Any]] = field(default_factory=dict)  # [method.<name>]
    checkpoints_per_decade: int = 10
    paper_table2: bool = False
    ties_at_target: bool = True
    source: str = ""
    run_timeout_s: float | None = None  # not part of a run's configuration: only failures move
    budget_sweep: tuple[int, ...] = ()

    def budget_for(self, problem: str) -> int:
        if problem in self.budgets:
            return int(self.budgets[problem])
        cell = budget_of_cell(problem)
        return int(self.budget if cell is None else cell)

    def pop_for(self, problem: str) -> int:
        """The population of the runs on ``problem`` (a cell's own with ``pop_size = "auto"``)."""
        if self.pop_size == AUTO_POP:
            return auto_pop_size(self.budget_for(problem))
        return int(self.pop_size)

    def settings(self) -> dict[str, Any]:
        """The study as plain data (stored as study.json beside the runs)."""
        return {
            "name": self.name, "description": self.description, "seed": self.seed,
            "runs": self.runs, "budget": self.budget, "budgets": dict(self.budgets),
            "pop_size": self.pop_size, "reference": self.reference,
            "methods": list(self.methods), "problems": [p.to_dict() for p in self.problems],
            "options": self.options, **({"method": self.custom_methods}
                                        if self.custom_methods else {}),
            "checkpoints_per_decade": self.checkpoints_per_decade,
            "paper_table2": self.paper_table2, "ties_at_target": self.ties_at_target,
            "source": self.source, "run_timeout_s": self.run_timeout_s,
            **({"budget_sweep": list(self.budget_sweep),
                "pop_sizes": {p.name: self.pop_for(p.name) for p in self.problems}}
               if self.budget_sweep or self.pop_size == AUTO_POP else {}),
        }

    def method(self, name: str) -> methods_mod.Method:
        """The registry's entry of one of the study's methods (its variants included)."""
        return methods_mod.get(name, self.custom_methods)

    def method_options(self, name: str) -> dict[str, Any]:
        """The options a method of the study runs with: its ``[options.<name>]``, or for a
        ``[method.<name>]`` variant the rest of its table."""
        if name in self.custom_methods:
            return {k: v for k, v in self.custom_methods[name].items() if k != "method"}
        return dict(self.options.get(name, {}))

    def tasks(self) -> list[dict[str, Any]]:
        """Every run of the study as a self-contained task (see :mod:`harness.worker`)."""
        out = []
        version = provenance.version()
        resolved = {}
        for spec in self.problems:
            budget = self.budget_for(spec.name)
            pop = self.pop_for(spec.name)
            marks = checkpoints(budget, self.checkpoints_per_decade)
            for method in self.methods:
                if (method, pop) not in resolved:
                    resolved[method, pop] = self.method(method).resolved(
                        self.method_options(method), pop)
                for run in range(self.runs):
                    config = run_config(self, spec, method, run, resolved=resolved[method, pop],
                                        version=version)
                    out.append({
                        "study": self.name,
                        "problem": spec.to_dict(),
                        "method": method,
                        **_runs_as(self, method),
                        "options": self.method_options(method),
                        "run": run,
                        "seed": config["seed"],
                        "budget": budget,
                        "pop_size": pop,
                        "config": config,
                        "config_hash": config_hash(config),
                        "checkpoints": marks,
                    })
        return out


def run_config(study: Study, spec: problems_mod.ProblemSpec, method: str, run: int, *,
               resolved: dict[str, Any] | None = None, version: str | None = None) -> dict:
    """What determines a run's result; a stored run is reused only if this is unchanged.

    Besides what the study file says, it holds every option the method runs with, defaults
    included (``resolved_options``), the resolution of the stored curves, and the toolkit's
    version: a changed default, or a release whose numbers differ, makes new runs instead of
    reusing old ones. (The git commit is recorded with each run but not compared: every commit
    would otherwise discard every stored run.) A user's optimiser or objective adds the hash
    of its source (``code``, and the problem's ``code``); a study's variant its base method."""
    options = study.method_options(method)
    problem = {"kind": problems_mod.config_kind(spec), "options": spec.options}
    if (revision := problems_mod.revision(spec)) is not None:
        problem["revision"] = revision
    if (code := problems_mod.code_identity(spec)) is not None:
        problem["code"] = code
    if (magnitudes := problems_mod.trial_magnitudes(spec)) is not None:
        problem["trial_magnitudes"] = magnitudes
    entry = study.method(method)
    extra = {"base_method": entry.base.name} if isinstance(entry, methods_mod.Variant) else {}
    if (code := entry.code()) is not None:
        extra["code"] = code
    if problems_mod.is_noisy(spec):  # scored noise-free at the method's recommended point
        problem["scored_at"] = "recommendation"
    return {
        "problem": problem,
        "method": method,
        "options": options,
        "resolved_options": (entry.resolved(options, study.pop_for(spec.name))
                             if resolved is None else resolved),
        "budget": study.budget_for(spec.name),
        "pop_size": study.pop_for(spec.name),
        "checkpoints_per_decade": study.checkpoints_per_decade,
        "study_seed": study.seed,
        "run": run,
        "seed": seeding.run_seed(study.seed, spec.name, method, run),
        "version": provenance.version() if version is None else version,
        **extra,
    }


def _runs_as(study: Study, method: str) -> dict[str, str]:
    """A variant's task names the registered method the worker runs (``base_method``)."""
    entry = study.method(method)
    return {"base_method": entry.base.name} if isinstance(entry, methods_mod.Variant) else {}


def config_hash(config: dict) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]


def checkpoints(budget: int, per_decade: int = 10) -> list[int]:
    """Evaluation counts at which curves are stored: log-spaced from 1, and the budget itself."""
    n = max(2, int(math.ceil(math.log10(max(budget, 2)) * per_decade)) + 1)
    marks = {int(round(10 ** (i / per_decade))) for i in range(n)}
    return sorted(m for m in marks | {budget} if 1 <= m <= budget)


# --------------------------------------------------------------------------------------------
# Loading and checking


def available_studies() -> dict[str, str]:
    """Shipped study name -> its one-line description."""
    out = {}
    for path in sorted(STUDIES_DIR.glob("*.toml")):
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            out[path.stem] = f"(unreadable: {exc})"
            continue
        lines = str(data.get("description", "")).strip().splitlines()
        out[path.stem] = lines[0] if lines else ""
    return out


def find_study_file(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.is_dir():
        raise StudyError(f"study file {str(path)!r} is a folder, not a study file (.toml)")
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise StudyError(f"study file {str(path)!r} does not exist")
        return path
    shipped = STUDIES_DIR / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    raise StudyError(
        f"unknown study {name_or_path!r}; valid choices: {', '.join(available_studies())} "
        "(or a path to a .toml file)"
    )


def load(name_or_path: str = "default", methods: list[str] | None = None) -> Study:
    """Read and check a study file (its fields: docs/harness.md, "A study file"). ``methods``, if
    given, replaces the file's methods before the check (keeping its reference method), so
    that a subset runs where some of the file's methods are not installed."""
    path = find_study_file(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"study file {str(path)!r} is not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise StudyError(f"study file {str(path)!r} is not UTF-8 text (byte {exc.start}); "
                         "TOML files are UTF-8") from None
    except OSError as exc:
        raise StudyError(f"study file {str(path)!r} cannot be read: {exc.strerror}") from None
    if methods and isinstance(data.get("methods"), list):
        listed = [_method_name(m) for m in data["methods"]]
        reference = data.get("reference")
        if reference is None:
            reference = default_reference(listed)
        reference = _method_name(reference)
        keep = [reference] if reference in listed and reference not in methods else []
        data = {**data, "methods": keep + list(methods)}
        if isinstance(data.get("options"), dict):
            data["options"] = {m: o for m, o in data["options"].items()
                               if _method_name(m) in data["methods"]}
    return from_dict(data, name=path.stem, source=_source_name(path))


def load_study(name_or_path: str = "default", *, methods: str | list[str] | None = None,
               problems: str | list[str] | None = None, runs: int | None = None,
               budget: int | None = None, seed: int | None = None) -> Study:
    """A study as ``python -m harness run NAME [flags]`` reads it: a shipped study's name or a
    TOML file's path, then the flags' overrides (:func:`override`, with their meaning: the
    reference method stays, ``budget`` replaces every problem's). ``methods`` and
    ``problems`` take a list or a comma-separated string, like the flags. A list that names
    nothing is refused, as the flags are (it would run the whole study)."""
    names = {"methods": split_names(methods), "problems": split_names(problems)}
    study = load(name_or_path, methods=names["methods"] or None)
    for flag, given in (("methods", methods), ("problems", problems)):
        if names[flag] == []:
            raise StudyError(f"study {study.name!r}: {flag}={given!r} names nothing; leave "
                             f"it out (None) to run the study's own selection")
    return override(study, **names, runs=runs, budget=budget, seed=seed)


def split_names(value: str | list[str] | None) -> list[str] | None:
    """Names given as a comma-separated string or a list (whose items may hold commas too, as
    ``--methods a,b c`` gives), stripped; None stays None."""
    if value is None:
        return None
    items = [value] if isinstance(value, str) else list(value)
    return [n.strip() for item in items for n in str(item).split(",") if n.strip()]


def _source_name(path: Path) -> str:
    """Where a study came from, as stored in ``study.json``: a shipped study by its place in
    the toolkit (``harness/studies/default.toml``, the same in every checkout, so that a rerun
    into a committed results folder does not change it), another file by the path given."""
    resolved = path.resolve()
    if resolved.parent == STUDIES_DIR.resolve():
        return f"harness/studies/{resolved.name}"
    return str(path)


def current_fields(data: dict[str, Any]) -> dict[str, Any]:
    """A study's fields (a study file's, or the settings stored beside its runs) under their
    current names (:data:`RENAMED_FIELDS`); giving both names of one field is refused."""
    both = sorted(old for old, new in RENAMED_FIELDS.items() if old in data and new in data)
    if both:
        raise StudyError(f"fields {both[0]!r} and {RENAMED_FIELDS[both[0]]!r} are one field "
                         f"(its former name and its name): give {RENAMED_FIELDS[both[0]]!r} only")
    return {RENAMED_FIELDS.get(key, key): value for key, value in data.items()}


def from_dict(data: dict[str, Any], *, name: str, source: str = "") -> Study:
    where = f"study {name!r}"
    data = current_fields(data)
    unknown = sorted(set(data) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise StudyError(
            f"{where}: unknown field {unknown[0]!r}; valid fields: "
            f"{', '.join(REQUIRED + OPTIONAL)}"
        )
    if data.get("budget_sweep") and "budget" not in data:  # the sweep gives every budget
        data = {**data, "budget": max(_sweep(data["budget_sweep"], where))}
    for key in REQUIRED:
        if key not in data:
            raise StudyError(f"{where}: missing field {key!r} (required: {', '.join(REQUIRED)})")
    study = Study(
        name=name,
        methods=tuple(_str_list(data["methods"], where, "methods")),
        problems=(),
        runs=_int(data["runs"], where, "runs", minimum=1),
        budget=_int(data["budget"], where, "budget", minimum=1),
        seed=_int(data.get("seed", DEFAULT_SEED), where, "seed", minimum=0),
        pop_size=_pop_size(data.get("pop_size", DEFAULT_POP), where),
        reference=(None if data.get("reference") is None else str(data["reference"])),
        description=str(data.get("description", "")),
        budgets={str(k): _int(v, where, f"budgets.{k}", minimum=1)
                 for k, v in _table(data.get("budgets", {}), where, "budgets").items()},
        options={str(k): dict(_table(v, where, f"options.{k}"))
                 for k, v in _table(data.get("options", {}), where, "options").items()},
        custom_problems={str(k): dict(_table(v, where, f"problem.{k}"))
                         for k, v in _table(data.get("problem", {}), where, "problem").items()},
        custom_methods={str(k): dict(_table(v, where, f"method.{k}"))
                        for k, v in _table(data.get("method", {}), where, "method").items()},
        checkpoints_per_decade=_int(data.get("checkpoints_per_decade", 10), where,
                                    "checkpoints_per_decade", minimum=1),
        paper_table2=_bool(data.get("paper_table2", False), where, "paper_table2"),
        ties_at_target=_bool(data.get("ties_at_target", True), where, "ties_at_target"),
        source=source,
        run_timeout_s=run_timeout(data.get("run_timeout_s"), where, "run_timeout_s"),
        budget_sweep=_sweep(data.get("budget_sweep", []), where),
    )
    names = _str_list(data["problems"], where, "problems")
    return check(study, problem_names=names)


def override(study: Study, *, methods: list[str] | None = None,
             problems: list[str] | None = None, runs: int | None = None,
             budget: int | None = None, seed: int | None = None) -> Study:
    """Apply command-line flags to a study and check the result again.

    ``--budget`` replaces the budget of every problem (per-problem budgets included), so the
    methods still share one budget per problem. ``--methods`` always keeps the study's
    reference method (its stored runs are reused): every other method is reported against it,
    so running a subset must not silently change what the marks compare with. ``--problems``
    keeps the per-problem budgets of the problems it selects.
    """
    where = f"study {study.name!r}"
    changes: dict[str, Any] = {}
    if methods:
        methods = [_method_name(m) for m in methods]
        if study.reference in study.methods and study.reference not in methods:
            methods.insert(0, study.reference)
        changes["methods"] = tuple(methods)
    if problems:
        changes["budgets"] = {k: v for k, v in study.budgets.items() if k in problems}
    if runs is not None:
        changes["runs"] = _int(runs, where, "--runs", minimum=1)
    if budget is not None:
        changes["budget"] = _int(budget, where, "--budget", minimum=1)
        changes["budgets"] = {}
        changes["budget_sweep"] = ()
    if seed is not None:
        changes["seed"] = _int(seed, where, "--seed", minimum=0)
    names = problems or [p.name for p in study.problems]
    if budget is not None:  # one budget: the cells of a sweep become their problems again
        names = list(dict.fromkeys(map(base_problem, names)))
    flagged = check(replace(study, **changes), problem_names=names)
    return replace(flagged, description=_described(study, flagged))


def _described(study: Study, flagged: Study) -> str:
    """The study's description, and a sentence on what the flags changed, if anything. (It is
    not part of any run's configuration: the stored runs are reused all the same.)"""
    changed = []
    if flagged.methods != study.methods:
        changed.append(f"methods {', '.join(flagged.methods)}")
    if [p.name for p in flagged.problems] != [p.name for p in study.problems]:
        changed.append(f"problems {', '.join(p.name for p in flagged.problems)}")
    if flagged.runs != study.runs:
        changed.append(f"{flagged.runs} runs")
    if any(flagged.budget_for(p.name) != study.budget_for(p.name) for p in flagged.problems):
        changed.append(f"budget {flagged.budget}")  # (only --budget changes one: all of them)
    if flagged.seed != study.seed:
        changed.append(f"seed {flagged.seed}")
    if not changed:
        return study.description
    text = study.description.strip()
    if text and not text.endswith((".", "!", "?")):
        text += "."
    return " ".join(filter(None, [text, f"This run differs from the study file: "
                                        f"{'; '.join(changed)}."]))


def check(study: Study, *, problem_names: list[str]) -> Study:
    """Resolve problem names and check methods, options, budgets and the reference."""
    where = f"study {study.name!r}"
    if not study.methods:
        raise StudyError(f"{where}: field 'methods' is empty")
    if not problem_names:
        raise StudyError(f"{where}: field 'problems' is empty")
    study = _canonical_method_names(study)
    problem_names = _cells(problem_names, study.budget_sweep)
    for field_name, items in (("methods", study.methods), ("problems", problem_names)):
        dupes = sorted({i for i in items if list(items).count(i) > 1})
        if dupes:
            raise StudyError(f"{where}: field {field_name!r} lists {dupes[0]!r} twice")
    _check_custom_methods(study)
    entries = {}
    for method in study.methods:
        try:
            entries[method] = study.method(method)
        except methods_mod.MethodError as exc:
            raise StudyError(f"{where}: field 'methods': {exc}") from None
    for method in study.options:
        if method in study.custom_methods:
            raise StudyError(f"{where}: field 'options.{method}': {method!r} is defined by "
                             f"[method.{method}], whose table holds its options")
        if method not in entries and method not in methods_mod.registered():
            raise StudyError(
                f"{where}: field 'options.{method}': unknown method; valid choices: "
                f"{', '.join(dict.fromkeys([*entries, *methods_mod.registered()]))}")
    for method, entry in entries.items():  # (before the options: checking them may import)
        if missing := entry.missing():
            raise StudyError(f"{where}: field 'methods': "
                             f"{methods_mod.missing_message(f'method {method!r}', missing)}")
    for method, entry in entries.items():
        label = f"method.{method}" if method in study.custom_methods else f"options.{method}"
        for pop in sorted({study.pop_for(name) for name in problem_names}):
            try:
                entry.check(study.method_options(method), pop)
            except methods_mod.MethodError as exc:
                raise StudyError(f"{where}: field {label!r}: {exc}") from exc
    specs = []
    for name in problem_names:
        try:
            spec = problems_mod.resolve(base_problem(name), study.custom_problems)
        except problems_mod.ProblemError as exc:
            raise StudyError(f"{where}: field 'problems': {exc}") from exc
        specs.append(replace(spec, name=name))
        missing = methods_mod.missing_packages(problems_mod.kind_of(specs[-1].kind).packages)
        if missing:
            raise StudyError(f"{where}: field 'problems': "
                             f"{methods_mod.missing_message(f'problem {name!r}', missing)}")
    for name in study.budgets:
        if name not in problem_names:
            raise StudyError(
                f"{where}: field 'budgets.{name}': not a problem of this study; valid choices: "
                f"{', '.join(problem_names)}"
            )
    for name in study.custom_problems:
        try:
            problems_mod.resolve(name)
        except problems_mod.ProblemError:
            continue  # (not a catalogue name: the study's own)
        raise StudyError(f"{where}: field 'problem.{name}': {name!r} is a problem of the "
                         "catalogue (`harness list problems`); give the study's own problem "
                         "another name")
    study = replace(study, problems=tuple(specs))
    _check_size(study, where)
    for spec in specs:
        budget = study.budget_for(spec.name)
        uses_population = [m for m in study.methods if entries[m].uses_population]
        if uses_population and budget < study.pop_for(spec.name):
            label = "budget" if spec.name not in study.budgets else f"budgets.{spec.name}"
            raise StudyError(
                f"{where}: field {label!r} is {budget}, below the population "
                f"(pop_size = {study.pop_for(spec.name)}); a budget must be at least one "
                "population"
            )
    reference = study.reference
    if reference is None:  # not given: the default, if the study runs it
        reference = default_reference(study.methods)
    elif reference not in study.methods:  # given: it must be run
        raise StudyError(
            f"{where}: field 'reference' is {reference!r}, not one of the study's methods: "
            f"{', '.join(study.methods)}"
        )
    return replace(study, reference=reference)


def _check_size(study: Study, where: str) -> None:
    """Refuse a study no machine could finish (:data:`MAX_RUNS`, :data:`MAX_EVALUATIONS`)
    before its runs are planned (planning alone would take as long)."""
    runs = study.runs * len(study.methods) * len(study.problems)
    if runs > MAX_RUNS:
        raise StudyError(f"{where}: {study.runs} runs x {len(study.methods)} methods x "
                         f"{len(study.problems)} problems = {runs} runs, beyond the limit of "
                         f"{MAX_RUNS} runs per study (field 'runs')")
    evaluations = sum(study.budget_for(p.name) for p in study.problems) * study.runs * len(
        study.methods)
    if evaluations > MAX_EVALUATIONS:
        raise StudyError(f"{where}: {evaluations:.3g} objective evaluations in all (runs x "
                         f"methods x budget), beyond the limit of {MAX_EVALUATIONS:.0e} per "
                         "study (fields 'budget', 'budgets', 'runs')")


def run_timeout(value: Any, where: str, name: str) -> float | None:
    """A per-run wall-time limit in seconds: a positive finite number, or None (no limit)."""
    if value is None:
        return None
    if not (is_finite_real(value) and value > 0):
        raise StudyError(f"{where}: field {name!r} must be a positive number of seconds, got "
                         f"{value!r}")
    return float(value)


def _pop_size(value: Any, where: str) -> int | str:
    """``pop_size``: a positive integer or "auto" (:func:`auto_pop_size` per cell)."""
    if isinstance(value, str):
        if value != AUTO_POP:
            raise StudyError(f"{where}: field 'pop_size' must be a positive integer or "
                             f"{AUTO_POP!r}, got {value!r}")
        return value
    return _int(value, where, "pop_size", minimum=1)


def _sweep(value: Any, where: str) -> tuple[int, ...]:
    """``budget_sweep``: a list of distinct positive integers (possibly empty)."""
    if not isinstance(value, list):
        raise StudyError(f"{where}: field 'budget_sweep' must be a list of budgets, "
                         f"got {value!r}")
    budgets = tuple(_int(v, where, "budget_sweep", minimum=1) for v in value)
    if len(set(budgets)) != len(budgets):
        raise StudyError(f"{where}: field 'budget_sweep' lists a budget twice: {list(budgets)}")
    return budgets


def _cells(names: list[str], sweep: tuple[int, ...]) -> list[str]:
    """The problems a study runs: with a budget sweep, every plain name once per budget
    (``exo@30``, ``exo@100``, ...); names that are cells already stay as they are."""
    if not sweep:
        return list(names)
    return [cell for name in names
            for cell in ([name] if budget_of_cell(name) is not None
                         else [f"{name}@{b}" for b in sweep])]


def _method_name(method: Any) -> Any:
    """Method names are case-insensitive ("PSO" is pso), as in metaheuristics.make; the runs
    are stored under the canonical name, so that the two spellings share them. Unknown names
    are left as they are (for the check to name them)."""
    return methods_mod.canonical(method)


def _check_custom_methods(study: Study) -> None:
    """The ``[method.<name>]`` tables: a new name (not a registered method's, not an import
    path) and a key ``method`` naming a registered method or a user's path (not another
    variant); its other keys are checked as that method's options with the other methods'."""
    where = f"study {study.name!r}"
    for name, table in study.custom_methods.items():
        label = f"method.{name}"
        if methods_mod.canonical(name) in methods_mod.registered():
            raise StudyError(f"{where}: field {label!r}: {name!r} is a registered method's "
                             "name; give the variant a name of its own")
        if methods_mod.is_user_path(name):
            raise StudyError(f"{where}: field {label!r}: a variant's name cannot hold ':'")
        base = table.get("method")
        if not isinstance(base, str):
            raise StudyError(f"{where}: field {label!r} needs method = \"<a registered method "
                             f"or package.module:Name>\", the method it runs; got {base!r}")
        if base in study.custom_methods:
            raise StudyError(f"{where}: field '{label}.method': {base!r} is another "
                             "[method.*] variant; name a registered method")
        try:
            methods_mod.get(base)
        except methods_mod.MethodError as exc:
            raise StudyError(f"{where}: field '{label}.method': {exc}") from None


def _canonical_method_names(study: Study) -> Study:
    spelled: dict[Any, Any] = {}
    for method in study.options:
        first = spelled.setdefault(_method_name(method), method)
        if first != method:
            raise StudyError(f"study {study.name!r}: fields 'options.{first}' and "
                             f"'options.{method}' are the same method; keep one")
    return replace(study, methods=tuple(map(_method_name, study.methods)),
                   options={_method_name(m): opts for m, opts in study.options.items()},
                   reference=_method_name(study.reference))


def _int(value: Any, where: str, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise StudyError(f"{where}: field {name!r} must be an integer, got {value!r}")
    if value < minimum:
        raise StudyError(f"{where}: field {name!r} must be at least {minimum}, got {value}")
    return value


def _bool(value: Any, where: str, name: str) -> bool:
    if not isinstance(value, bool):
        raise StudyError(f"{where}: field {name!r} must be true or false, got {value!r}")
    return value


def _str_list(value: Any, where: str, name: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise StudyError(f"{where}: field {name!r} must be a list of names, got {value!r}")
    return list(value)


def _table(value: Any, where: str, name: str) -> dict:
    if not isinstance(value, dict):
        raise StudyError(f"{where}: field {name!r} must be a table, got {value!r}")
    return value
