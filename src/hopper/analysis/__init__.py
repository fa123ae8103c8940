"""Measurements over saved or fresh simulations: ROS@T with intervals, maps, survival curves.

Data only: nothing here draws or prints (plots live in :mod:`hopper.viz`).
"""

from hopper.analysis.stats import (
    PairedTable,
    mcnemar_exact,
    paired_table,
    rmst,
    survival_curve,
    wilson_interval,
)

__all__ = [
    "PairedTable",
    "mcnemar_exact",
    "paired_table",
    "rmst",
    "survival_curve",
    "wilson_interval",
]
