"""The sweep engine: results in the items' order whatever order they finish in, through every
executor, with one progress line per item."""

from __future__ import annotations

import time

import pytest

from offboard.studies.sweep import InProcess, ProcessPool, executor_for, run_sweep


def _slow_square(x: int) -> int:
    time.sleep(0.05 * (5 - x))  # later items finish first in a pool
    return x * x


@pytest.mark.parametrize("make", [InProcess, lambda: ProcessPool(2)])
def test_results_in_items_order_with_progress(make):
    lines = []
    with make() as ex:
        out = run_sweep(range(5), _slow_square, ex, progress=lines.append,
                        describe=lambda item, r: f"{item}->{r}")
    assert out == [0, 1, 4, 9, 16]
    assert len(lines) == 5 and lines[-1].startswith("[  5/5]")
    assert sorted(line.split("] ")[1].split(" (")[0] for line in lines) == \
        sorted(f"{k}->{k * k}" for k in range(5))


def test_pool_is_reused_across_calls_and_closed():
    ex = ProcessPool(2)
    assert run_sweep([1, 2], _slow_square, ex) == [1, 4]
    pool = ex._pool
    assert run_sweep([3], _slow_square, ex) == [9]
    assert ex._pool is pool
    ex.close()
    assert ex._pool is None


def test_executor_for_picks_by_jobs():
    assert isinstance(executor_for(1), InProcess)
    with executor_for(2) as ex:
        assert isinstance(ex, ProcessPool) and ex.workers == 2
    with pytest.raises(ValueError):
        ProcessPool(0)


def _boom(x):
    if x == 2:
        raise RuntimeError("run 2 failed")
    return x


def test_a_failing_item_raises_and_the_pool_survives_close():
    with ProcessPool(2) as ex:
        with pytest.raises(RuntimeError, match="run 2 failed"):
            run_sweep(range(4), _boom, ex)
