"""The paper's preprocessing with pandas and scipy, the reference the Rust implementation is
checked against: reads a CSV of columns (one channel each), applies a trailing 10-sample mean
(min_periods=1), savgol_filter(x, 41, 2) (mode interp) and subtracts the mean of the 5 filtered
samples before row BEFORE; writes the result as CSV to stdout with full precision."""
import sys

import numpy as np
import pandas as pd
from scipy.signal import savgol_filter

path, before = sys.argv[1], int(sys.argv[2])
frame = pd.read_csv(path)
out = {}
for name in frame.columns:
    x = frame[name].rolling(10, min_periods=1).mean().to_numpy()
    y = savgol_filter(x, 41, 2)
    out[name] = y - y[before - 5:before].mean()
pd.DataFrame(out).to_csv(sys.stdout, index=False, float_format="%.17g")
