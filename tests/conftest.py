"""Shared pytest configuration: the hypothesis profile that keeps the suite fast, and one BLAS
thread per process."""

from __future__ import annotations

import os

# On the 2-core CI machine BLAS's own threads fight the suite's (Ray workers, rayon, subprocesses):
# statsmodels' ARIMA fits took 3.7x longer under load with OpenBLAS's default threads. The numpy
# reference does its small products without BLAS, so no compared result depends on this.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from hypothesis import HealthCheck, settings  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(1)

settings.register_profile(
    "tailwncs",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("thorough", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "tailwncs"))
