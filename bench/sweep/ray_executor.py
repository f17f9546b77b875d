"""Sweep cells as Ray tasks, for users who outgrow one machine.

Each cell is one task asking for ``cpus_per_cell`` CPUs (its torch and XLA thread count)
and one GPU only when its device is not ``cpu``. Every cell carries the tracking URI and
cache folder the driver resolved, so a worker node never falls back to its own default
store; with several machines that URI must be a server every node reaches
(``--tracking-uri http://...``). Worker output reaches the driver, each line of a cell's
own messages prefixed with its cell id. A task whose worker dies (a killed process, a lost
node) is recorded as failed here; its MLflow run stays unfinished, and rerunning the sweep
runs that cell again.
"""

from __future__ import annotations

import os

from bench.errors import missing_extra
from bench.registry import PLUGINS_VARIABLE

LOCAL_ADDRESSES = (None, "", "local")  # a cluster this process starts for itself


class OnRay:
    """The cells as Ray tasks of the cluster at ``address`` (one this process starts for
    itself where the address is local)."""

    workers = 1  # for the progress bar's ETA: Ray decides how many run at once

    def __init__(self, address: str | None, cpus_per_cell: int = 1, use_gpu: bool = False):
        self.address, self.cpus_per_cell, self.use_gpu = address, cpus_per_cell, use_gpu

    def run(self, jobs):
        from bench.sweep.executors import run_cell

        try:
            import ray
        except ModuleNotFoundError as err:
            raise missing_extra(err, "--executor ray") from None

        started_here = not ray.is_initialized()
        if started_here:
            # Workers must know the same methods as the driver: plugins named by environment.
            plugins = os.environ.get(PLUGINS_VARIABLE)
            runtime_env = {"env_vars": {PLUGINS_VARIABLE: plugins}} if plugins else None
            ray.init(address=None if self.address in LOCAL_ADDRESSES else self.address,
                     include_dashboard=False, log_to_driver=True, ignore_reinit_error=True,
                     runtime_env=runtime_env)
        try:
            gpus = 1 if self.use_gpu and ray.cluster_resources().get("GPU", 0) >= 1 else 0
            remote = ray.remote(num_cpus=self.cpus_per_cell, num_gpus=gpus,
                                max_retries=0)(run_cell)
            pending = {remote.remote(job, self.cpus_per_cell): job for job in jobs}
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                for ref in finished:
                    job = pending.pop(ref)
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as err:  # the worker died under the cell
                        yield {"cell": job.cell, "status": "FAILED",
                               "reason": f"{type(err).__name__}: {str(err).splitlines()[0]}"}
        finally:
            if started_here:
                ray.shutdown()
