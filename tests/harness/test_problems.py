"""Problem names and options (harness/problems.py): catalogue names resolved, bad options
named, noise seeds, the exoskeleton, robust and BBOB problems.
"""

from __future__ import annotations

import numpy as np
import pytest

from harness import problems


def test_problem_names_resolve_and_unknown_ones_list_choices():
    assert problems.resolve("F3").options == {"function": "F3"}
    assert problems.resolve("F4-rotated").options["rotate"] is True
    assert problems.resolve("bbob-f3-i2-d5").options == {"fid": 3, "instance": 2, "dim": 5}
    robust = problems.resolve("exo-robust")
    assert isinstance(robust.options["scenario"], list) and len(robust.options["scenario"]) > 1
    with pytest.raises(problems.ProblemError, match="valid choices: F1"):
        problems.resolve("F0")
    with pytest.raises(problems.ProblemError, match="unknown option 'scenarioo'"):
        problems.resolve("x", {"x": {"kind": "exo", "scenarioo": "weak"}})


def test_an_exo_problems_weights_reach_the_task():
    from exo_env import Weights

    table = problems.resolve("w", {"w": {"kind": "exo", "weights": {"rho_error": 10.0}}})
    listed = problems.resolve("w", {"w": {"kind": "exo", "weights": [10, 0.4]}})
    for spec in (table, listed):
        problem = problems.build(spec)
        assert problem.evaluate.task.weights == Weights(rho_error=10.0)
    x = np.array([[2.0, 12.0, 52.0]])  # the paper's optimum, where both terms count
    default = problems.build(problems.resolve("exo")).evaluate(x)
    assert problems.build(table).evaluate(x)[0] < default[0]  # half the error term's weight


@pytest.mark.parametrize("options, words", [
    ({"weights": [1.0, 2.0, 3.0, 4.0]}, ["'weights'", "1 to 3 numbers"]),
    ({"weights": {"rho": 1.0}}, ["'weights'", "unknown weight 'rho'", "rho_error"]),
    ({"weights": {"rho_error": "big"}}, ["'weights'", "rho_error must be a number"]),
    ({"weights": {"rho_error": -1.0}}, ["'weights'", "rho_error"]),
    ({"weights": 3.0}, ["'weights'", "table"]),
    ({"per_joint": "no"}, ["'per_joint'", "true or false", "'no'"]),
    ({"target": "abc"}, ["'target'", "number", "'abc'"]),
])
def test_bad_exo_options_name_the_problem(options, words):
    with pytest.raises(problems.ProblemError) as error:
        problems.resolve("mine", {"mine": {"kind": "exo", **options}})
    message = str(error.value)
    assert "problem 'mine'" in message
    for word in words:
        assert word in message


@pytest.mark.parametrize("options, words", [
    ({"function": "F1", "dim": "30"}, ["'dim'", "positive integer"]),
    ({"function": "F7", "dim": 30}, ["'dim'", "F7 is 2-dimensional"]),
    ({"function": "F1", "target_tol": -1e-3}, ["'target_tol'", "at least 0"]),
    ({"function": "F1", "target": float("nan")}, ["'target'", "number"]),
])
def test_bad_numeric_options_name_the_problem(options, words):
    with pytest.raises(problems.ProblemError) as error:
        problems.resolve("mine", {"mine": {"kind": "seed", **options}})
    for word in words:
        assert word in str(error.value)


def test_noisy_problem_reproduces_from_its_seed():
    spec = problems.resolve("F3")
    X = np.full((4, 30), 0.1)
    a = problems.build(spec, noise_seed=1).evaluate(X)
    b = problems.build(spec, noise_seed=1).evaluate(X)
    c = problems.build(spec, noise_seed=2).evaluate(X)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert problems.build(spec).target is None  # noise: no success target
    assert problems.build(problems.resolve("F1")).target == pytest.approx(1e-8)


def test_the_exoskeleton_task_is_built_once_per_process():
    spec = problems.resolve("exo")
    first = problems.build(spec, noise_seed=1)
    assert problems.build(spec, noise_seed=2).evaluate.task is first.evaluate.task  # (its
    # counters are the run's own: tests/harness/test_hilo.py)
    assert first.dim == 3 and first.target == pytest.approx(first.f_opt * 1.001)  # J* + 0.1 %


def test_robust_exo_and_bbob_problems_build_and_evaluate():
    robust = problems.build(problems.resolve("exo-robust"))
    nominal = problems.build(problems.resolve("exo"))
    P = np.array([[2.0, 12.0, 52.0], [5.0, 30.0, 80.0]])
    assert robust.evaluate(P).shape == (2,) and np.all(np.isfinite(robust.evaluate(P)))
    assert not np.allclose(robust.evaluate(P), nominal.evaluate(P))  # averaged over scenarios
    pytest.importorskip("ioh")
    bbob = problems.build(problems.resolve("bbob-f1-i1-d5"))
    assert bbob.dim == 5 and bbob.target == pytest.approx(bbob.f_opt + 1e-8)
    values = bbob.evaluate(np.zeros((3, 5)))
    assert values.shape == (3,) and np.all(values >= bbob.f_opt)
