"""Sweeps: the Cartesian product of a spec's dimensions (dates, sites, radii, planners,
aircraft values), the model alone (vectorised batches) or full rehearsals, on a local process
pool or a Dask cluster; results as CSV/Parquet rows, figures (docs/design.md, "Sweeps")."""

from .runner import run_sweep
from .spec import Case, SweepSpec, load_spec, spec_from_mapping

__all__ = ["run_sweep", "Case", "SweepSpec", "load_spec", "spec_from_mapping"]
