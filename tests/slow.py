"""The default run's share of the exhaustive test families (marker ``slow``).

``python -m pytest`` deselects the tests marked ``slow`` (pyproject addopts ``-m "not slow"``);
``python -m pytest -m slow`` runs them, and .ci/run runs both. A family that is slow as a whole
(the combination matrix, long simulations, fuzzing, hypothesis tests with many examples) keeps
a representative part in the default run, so every code path is still run there:

- ``split(values, fast)``: parametrize over all ``values``, those not in ``fast`` marked slow;
- ``examples(fast, slow)`` with ``run_examples``: one hypothesis test at two example counts,
  the small one by default, the large one marked slow;
- ``configs(paths)``: the bundled configs, those beyond one per design kind (REPRESENTATIVE)
  marked slow, for a test that runs the same code on each;
- a single long scenario (seconds of simulation, a PIL build and run, a measurement round trip,
  a search) whose code a shorter test runs by default: marked ``@pytest.mark.slow`` where it
  stands.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import pytest
from hypothesis import given, settings


def split(values: Iterable, fast: Iterable, ids: Callable | None = None) -> list:
    """pytest params of ``values`` in their order; those not in ``fast`` carry the slow mark.
    Every member of ``fast`` must be one of ``values``."""
    values, fast = list(values), list(fast)
    missing = [f for f in fast if f not in values]
    assert not missing, f"not among the values: {missing}"
    return [pytest.param(v, id=None if ids is None else ids(v), marks=() if v in fast else pytest.mark.slow)
            for v in values]


REPRESENTATIVE = ("rickwaertz2021", "ahmed2016-observer-dob", "ahmed2016-state-feedback", "ahmed2016-zero-power")
"""One bundled config per design kind: the paper cascade with its zero-current loop, the CDM
cascade with observer and DOB, state feedback, zero power."""


def configs(paths: Iterable, also: Iterable[str] = ()) -> list:
    """pytest params of the config ``paths`` (ids: their stems); those whose stem is neither in
    REPRESENTATIVE nor in ``also`` carry the slow mark."""
    paths = list(paths)
    keep = {*REPRESENTATIVE, *also}
    return split(paths, [p for p in paths if p.stem in keep], ids=lambda p: p.stem)


def examples(fast: int, slow: int) -> list:
    """The ``examples`` params of a hypothesis test: ``fast`` examples in the default run (none
    when ``fast`` is 0), ``slow`` examples marked slow."""
    return [*([pytest.param(fast, id=f"{fast}-examples")] if fast else []),
            pytest.param(slow, id=f"{slow}-examples", marks=pytest.mark.slow)]


def run_examples(test: Callable, examples: int, strategies: dict, fixed: dict | None = None, **options) -> None:
    """Run the plain function ``test`` as a hypothesis test: ``given(**strategies)`` draws its
    arguments, ``fixed`` (pytest fixtures, parameters) adds the others, on ``examples``
    examples (``settings(max_examples=examples, deadline=None, **options)``)."""
    fixed = fixed or {}

    def example(**drawn):
        test(**fixed, **drawn)

    # hypothesis names the falsifying call by the test, and keys its example database by it
    example.__name__ = example.__qualname__ = test.__name__
    # (and by the parameters among ``fixed``; a fixture such as tmp_path changes every run)
    params = sorted((k, v) for k, v in fixed.items() if isinstance(v, (str, int, float, bool, tuple)))
    example._hypothesis_internal_add_digest = f"{test.__module__}.{test.__qualname__} {params}".encode()
    settings(max_examples=examples, deadline=None, **options)(given(**strategies)(example))()
