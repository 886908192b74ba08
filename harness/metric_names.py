"""The names of the metric families (docs/metrics.md), apart from their arithmetic: the
command line's parsers (`penumbra tune`'s targets) read them without importing numpy.
harness.metrics re-exports them."""
from __future__ import annotations

HARD_SHADOW_NAMES = ("acne_rate", "leak_rate", "acne_mae", "leak_mae", "edge_error")
SOFT_SHADOW_NAMES = ("penumbra_mae", "penumbra_rmse", "umbra_error", "lit_error")
ENV_NAMES = ("env_rmse", "env_relmse", "env_de2000_mean", "env_de2000_p95", "env_flip")
