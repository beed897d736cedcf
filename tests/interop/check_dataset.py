"""Read a Scensory dataset version with the stock tools (pyarrow, DuckDB) and print a JSON summary
for the Rust interop test: per window table, row counts per split from both readers and the
feature shape after the reshape a training script does; and the samples table's row count."""
import json
import sys

import duckdb
import numpy as np
import pyarrow.dataset as ds

version = sys.argv[1]


def table_summary(name, shape):
    table = ds.dataset(f"{version}/{name}", format="parquet", partitioning="hive").to_table()
    features = np.stack(table.column("features").to_numpy(zero_copy_only=False)).reshape(-1, *shape)
    by_split = {}
    for split in table.column("split").to_pylist():
        by_split[split] = by_split.get(split, 0) + 1
    duck = duckdb.sql(
        f"select split, count(*) from read_parquet('{version}/{name}/*/*.parquet', hive_partitioning = true) group by split"
    ).fetchall()
    return {
        "pyarrow": by_split,
        "duckdb": {s: n for s, n in duck},
        "shape": list(features.shape),
        "finite": bool(np.isfinite(features).all()),
        "gas_min": float(features[..., :7].min()),
        "columns": table.schema.names,
    }


samples = duckdb.sql(
    f"select count(*) from read_parquet('{version}/samples/*/*.parquet', hive_partitioning = true)"
).fetchall()[0][0]
print(json.dumps({
    "windows_single": table_summary("windows_single", (30, 9)),
    "windows_multi": table_summary("windows_multi", (30, 6, 9)),
    "samples": samples,
}))
