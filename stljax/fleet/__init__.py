"""Fleet verification: Parquet/Arrow/pandas tables of trajectories, split into tasks, run here
or on a Dask cluster, gathered into one result.

May import: stljax.verification, stljax.kernels, stljax.language and the root helpers; never a
CLI. pyarrow and dask are optional (``stlkit[fleet]``) and imported when used.
"""

from stljax.fleet.run import verify
from stljax.fleet.tables import TableLayout
from stljax.fleet.tables import Tables
from stljax.fleet.tables import is_table
from stljax.fleet.tables import open_tables
from stljax.fleet.tasks import DEFAULT_TASK_BYTES

__all__ = ["DEFAULT_TASK_BYTES", "TableLayout", "Tables", "is_table", "open_tables", "verify"]
