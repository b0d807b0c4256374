"""The loky pool is started while prep scans the tree, and the tasks then run in those same workers."""

from __future__ import annotations

import os
from types import SimpleNamespace

import joblib

from savo.prep.parallel import PoolWarmer


def test_the_warmed_workers_are_the_ones_that_run_the_tasks():
    warmer = PoolWarmer(SimpleNamespace(workers=2, backend="loky"))
    warmer.wait()
    assert len(warmer.pids) == 2 and os.getpid() not in warmer.pids
    ran_in = joblib.Parallel(n_jobs=2, backend="loky")(joblib.delayed(os.getpid)() for _ in range(6))
    # a restarted pool would run every task in new processes (one warmed worker may have taken both warm-ups)
    assert set(ran_in) & set(warmer.pids)


def test_nothing_is_started_for_one_worker_or_for_dask():
    for config in (SimpleNamespace(workers=1, backend="loky"), SimpleNamespace(workers=2, backend="dask")):
        warmer = PoolWarmer(config)
        assert warmer.thread is None
        warmer.wait()
        assert warmer.pids == []
