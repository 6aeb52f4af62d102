"""Per-direction work on several processes (finemotion.core.parallel): the same results, never a hang.

* ``map_indices`` returns what the calls return in this process, in order,
  for any number of jobs; progress counts up to n.
* A failing child is an error naming it, not a hang and not a wrong table.
* A stop condition that fires while the children work kills them and
  propagates its own exception.
* ``synthesize(jobs=2)`` plans the very strategy ``synthesize(jobs=1)`` does.
"""

from __future__ import annotations

import multiprocessing
import os

import pytest

from finemotion.core import parallel
from finemotion.core.geometry import build_free_space
from finemotion.core.synthesis import synthesize
from tests.geometries import load_example

needs_fork = pytest.mark.skipif(not parallel.fork_available(), reason="forked workers are used on Linux only")


def _square_and_pid(j, stop):
    stop()
    return j * j, os.getpid()


@needs_fork
def test_forked_results_are_the_in_process_ones_in_order():
    seen = []
    out = parallel.map_indices(_square_and_pid, 40, 2, done=seen.append)
    assert [v for v, _ in out] == [j * j for j in range(40)]
    # The work really ran in two other processes.
    assert len({pid for _, pid in out}) == 2 and os.getpid() not in {pid for _, pid in out}
    assert seen == list(range(1, 41))
    assert not multiprocessing.active_children()
    inline = parallel.map_indices(_square_and_pid, 40, 1)
    assert [v for v, _ in inline] == [v for v, _ in out] and {pid for _, pid in inline} == {os.getpid()}


def test_too_few_indices_run_in_this_process():
    out = parallel.map_indices(_square_and_pid, parallel.MIN_PER_JOB, 8)
    assert {pid for _, pid in out} == {os.getpid()}
    assert parallel.resolve_jobs(0) == parallel.usable_cores() >= 1 and parallel.resolve_jobs(3) == 3


def _fails_at_7(j, stop):
    if j == 7:
        raise ValueError("no complex for direction 7")
    return j


def _dies_at_5(j, stop):
    if j == 5:
        os._exit(3)
    return j


@needs_fork
def test_a_failing_child_is_an_error_naming_why():
    with pytest.raises(RuntimeError, match="no complex for direction 7"):
        parallel.map_indices(_fails_at_7, 20, 2)
    with pytest.raises(RuntimeError, match="exit code 3"):
        parallel.map_indices(_dies_at_5, 20, 2)
    assert not multiprocessing.active_children()


class _Stop(Exception):
    pass


def _blocks(j, stop):
    # Never returns: only the parent's stop condition can end this work.
    os.read(_blocks.fd, 1)
    return j


@needs_fork
def test_a_stop_kills_the_children_and_propagates():
    r, w = os.pipe()
    _blocks.fd = r
    calls = []

    def check():
        calls.append(1)
        if len(calls) > 3:
            raise _Stop("deadline")

    try:
        with pytest.raises(_Stop):
            parallel.map_indices(_blocks, 20, 2, check=check)
    finally:
        os.close(r)
        os.close(w)
    assert not multiprocessing.active_children()


@needs_fork
@pytest.mark.parametrize("name", ["chamfered-peg", "lmt-fig11-two-motions"])
def test_two_jobs_plan_the_same_strategy(name):
    task = load_example(name)
    space = build_free_space(task)
    one = synthesize(task, space=space, certify=False, jobs=1)
    two = synthesize(task, space=space, certify=False, jobs=2)
    assert one.status == two.status
    assert one.strategy.to_dict() == two.strategy.to_dict()
    for key in ("direction_classes", "terminal_sets", "start_sets"):
        assert one.stats[key] == two.stats[key], key
