"""Read a Scensory dataset version with the stock tools (pyarrow, DuckDB) and print a JSON summary
for the Rust interop test: row counts per split from both readers, the feature shape after the
reshape a training script does, and the samples table's row count."""
import json
import sys

import duckdb
import numpy as np
import pyarrow.dataset as ds

version = sys.argv[1]
windows = ds.dataset(f"{version}/windows_single", format="parquet", partitioning="hive")
table = windows.to_table()
features = np.stack(table.column("features").to_numpy(zero_copy_only=False)).reshape(-1, 30, 9)
by_split = {}
for split in table.column("split").to_pylist():
    by_split[split] = by_split.get(split, 0) + 1
duck = duckdb.sql(
    f"select split, count(*) from read_parquet('{version}/windows_single/*/*.parquet', hive_partitioning = true) group by split"
).fetchall()
samples = duckdb.sql(
    f"select count(*) from read_parquet('{version}/samples/*/*.parquet', hive_partitioning = true)"
).fetchall()[0][0]
print(json.dumps({
    "pyarrow": by_split,
    "duckdb": {s: n for s, n in duck},
    "shape": list(features.shape),
    "finite": bool(np.isfinite(features).all()),
    "samples": samples,
    "columns": table.schema.names,
}))
