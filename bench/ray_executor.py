"""Sweep cells as Ray tasks, for users who outgrow one machine.

Each cell is one task asking for the CPUs (and GPU, where the cluster has one) that one
run uses. With several machines, point every run at a shared MLflow server
(``--tracking-uri http://...``): a local sqlite file is not shared between hosts.
"""

from __future__ import annotations

import os

from bench.registry import PLUGINS_VARIABLE


def run_on_ray(jobs, address, run_cell, on_progress, cpus_per_cell: int = 1):
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        # Workers must know the same methods as the driver: plugins named by environment.
        plugins = os.environ.get(PLUGINS_VARIABLE)
        runtime_env = {"env_vars": {PLUGINS_VARIABLE: plugins}} if plugins else None
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 ignore_reinit_error=True, runtime_env=runtime_env)
    try:
        gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
        remote = ray.remote(num_cpus=cpus_per_cell, num_gpus=gpus)(run_cell)
        pending = [remote.remote(*job, cpus_per_cell) for job in jobs]
        while pending:
            on_progress(len(pending))
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                yield ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()
