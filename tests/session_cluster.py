"""The session's Dask cluster (tests/conftest.py, ``dask_scheduler``), run in a process of its
own: a LocalCluster of two single-threaded worker processes, as the engine starts one, whose
scheduler's address is printed on the first line; it closes when standard input does.

Its own process, not the test process, so that no scheduler thread allocates inside the
tests that count the collector's passes (tests/test_simulate.py)."""

from __future__ import annotations

import logging
import sys

if __name__ == "__main__":
    from dask.distributed import LocalCluster

    from sot2_drake.experiments.engine import warm_worker

    warm_worker()  # as the engine does: a cold numba cache filled here, the workers load it
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        print(cluster.scheduler_address, flush=True)
        sys.stdin.read()
