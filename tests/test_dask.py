"""The Dask backend shards the runs over a dask.distributed cluster and matches the local backend exactly."""

import warnings

import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.sim import monte_carlo

distributed = pytest.importorskip("dask.distributed")


def test_dask_backend_equals_local():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Kd = ct.c2d(ct.ss(paper.reduced_controller("pitch")), 1e-3, "tustin")
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    local = monte_carlo(G, W, Kd, n=40, seed=7, keep=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = monte_carlo(G, W, Kd, n=40, seed=7, keep=2, backend="dask", client=client, n_shards=5)
    for name in ("overshoot", "settling_time", "iae", "u_peak", "stable", "delta_gain", "delta_kind"):
        np.testing.assert_array_equal(getattr(remote, name), getattr(local, name))
    assert len(remote.traces) == 2
    np.testing.assert_array_equal(remote.traces[1]["y"], local.traces[1]["y"])
