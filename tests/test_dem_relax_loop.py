"""The DEM workers' relaxation loop: when an unbalanced ratio has stopped falling
(hmpnm/backends/dem/_worker_io.py)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

import hmpnm.backends.dem as dem


@pytest.fixture(scope="module")
def worker_io():
    """The module as the worker scripts import it: their folder on sys.path."""
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(Path(dem.__file__).parent))
        yield importlib.import_module("_worker_io")


def test_a_ratio_falling_slowly_but_steadily_has_not_stopped(worker_io):
    """0.2 % a check (4.9 % over 25 checks, 33 % over 200): still relaxing, as
    LIGGGHTS' S48 on the random 400-grain pack was where a 25-check window called
    it stalled."""
    slow = [1e-3 * 0.998**k for k in range(2 * worker_io.STALL_WINDOW)]
    assert not worker_io.stalls(slow, 1e-5)


def test_a_ratio_that_oscillates_without_falling_has_stopped(worker_io):
    """Alternating between 5e-4 and 7.5e-4 for two windows: stopped; one check
    fewer than two windows is too few to say."""
    osc = [5e-4 * (1 + 0.5 * (k % 2)) for k in range(2 * worker_io.STALL_WINDOW)]
    assert worker_io.stalls(osc, 1e-5)
    assert not worker_io.stalls(osc[:-1], 1e-5)


def test_a_ratio_near_its_tolerance_is_never_called_stopped(worker_io):
    """Within 10× of the tolerance the loop's own test decides."""
    flat = [5e-5] * (2 * worker_io.STALL_WINDOW)
    assert not worker_io.stalls(flat, 1e-5)
