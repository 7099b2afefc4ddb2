"""The docstring examples of the public API run as written (Gymnasium-style doctests), and the
package exports what its docs name."""

import doctest
import importlib

import pytest

MODULES = ["gazegoal", "gazegoal.data.dataset", "gazegoal.segmentation.segment", "gazegoal.goals.schemes",
           "gazegoal.study.intervals", "gazegoal.study.generalization", "gazegoal.goals.episodes",
           "gazegoal.data.machine", "gazegoal.goals.wrappers", "gazegoal.envs.tasks", "gazegoal.training.config",
           "gazegoal.training.actor", "gazegoal.training.success", "gazegoal.lazy"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} fail (run python -m doctest -v)"


def test_public_api():
    import gazegoal

    assert all(hasattr(gazegoal, name) for name in gazegoal.__all__)
    for name in gazegoal.__all__:
        value = getattr(gazegoal, name)
        if isinstance(value, type):
            assert value.__doc__, f"gazegoal.{name} has no docstring"


def test_the_studys_public_api():
    """gazegoal.study's names (its docstring's API) resolve, each a documented function."""
    import gazegoal.study

    for name in gazegoal.study.__all__:
        assert callable(getattr(gazegoal.study, name)) and getattr(gazegoal.study, name).__doc__, name
    assert set(gazegoal.study.__all__) <= set(dir(gazegoal.study))
