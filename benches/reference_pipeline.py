"""Reference dataset build in pandas + scipy: the paper-style Python pipeline that the Rust
builder (`scensory dataset build`) is benchmarked against (DESIGN section 9: the Rust build must be
at least 20x faster on the same recordings), and the independent check of its row counts.

It implements DESIGN section 7 as the Rust side does (`dataset/src/pipeline/`, `labeling/src/`):
100 ms grid (first sample of a cell kept, gaps of up to 5 empty cells interpolated, longer gaps
split segments), per segment a trailing mean over 10 samples and a Savitzky-Golay filter (41,
order 2, mode `interp`), the baseline of the 5 filtered cells before `present`, the positive
shift fitted on the training split (window features only; `samples` keeps the gas unshifted), single-array windows (stable pose, distance band, boundary
filter) and multi-array windows (boundary filter about the testbed centre). A message's time is
its MCAP log time, as in the Rust reader (`dataset/src/recording.rs`).

Run:

    python3 benches/reference_pipeline.py --recordings DIR --splits FILE --out DIR [--stride 10]

DIR holds one `.mcap` recording per trial; FILE is `{"format": 1, "trials": {"<id>": "train" |
"validation" | "test"}}` (unlisted trials are "train"). The `samples/`, `windows_single/` and
`windows_multi/` folders under `--out` are replaced. One JSON line with counts and timings goes
to stdout; skipped files are reported on stderr.

Needs: python3 -m pip install mcap mcap-ros2-support numpy pandas scipy pyarrow
"""

import argparse
import json
import resource
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.signal import savgol_filter
from scipy.spatial.distance import pdist

GRID_NS = 100_000_000
MAX_GAP_CELLS = 5  # floor(0.5 s / 100 ms): a gap of 5 empty cells is filled, 6 split
MEAN_SAMPLES = 10
SAVGOL_WINDOW = 41
BASELINE_CELLS = 5
WINDOW = 30
STABLE_NS = 7_000_000_000
STABLE_TOLERANCE_M = 0.05
DISTANCE_BAND_M = (0.1, 0.65)
BOUNDARY_RAD = np.deg2rad(10.0)

GAS = ["mq3", "mq7", "mq135", "mq136", "mq138", "tgs2602", "hcho"]
CHANNELS = GAS + ["humidity", "temperature"]
FILTERED = [f"{c}_filtered" for c in GAS]
FEATURES = FILTERED + ["humidity", "temperature"]
PHASES = ["purge", "baseline", "load", "present", "unload"]
POSE = ["source_x_m", "source_y_m", "source_z_m"]
FRAME_COLUMNS = [
    "array_id", "cell", *CHANNELS, "interpolated", "segment", *FILTERED, "time", "phase", *POSE
]
SPLITS = ["train", "validation", "test"]
ARRAY_TOPIC_PREFIX = "/scensory/array"  # /scensory/array{id}/sample
SOURCE_TOPIC = "/scensory/source/pose"
EVENTS_TOPIC = "/scensory/events"
NO_END_NS = np.iinfo(np.int64).max


@dataclass
class Recording:
    """What one trial's MCAP file holds, as far as the build needs it."""

    trial: dict
    rig: dict | None
    samples: pd.DataFrame  # t, array_id, CHANNELS; file order
    poses: pd.DataFrame  # t, x, y, z; file order
    events: list  # (t, kind, phase); file order


@dataclass
class Trial:
    """One trial preprocessed: the rows of its `samples` table and its keys."""

    trial_id: str
    day: int
    species: str
    sample: str
    split: str
    rig: dict
    frame: pd.DataFrame  # FRAME_COLUMNS: one row per grid cell of every usable array
    arrays_usable: bool


def read_recording(path: Path) -> Recording:
    """Decodes the samples, source poses, events and metadata of one recording. A message's time
    is its MCAP log time, as in the Rust reader."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: json.loads(m.metadata.get("json", "")) for m in reader.iter_metadata()}
        summary = reader.get_summary()
        arrays = [c.topic for c in summary.channels.values()
                  if c.topic.startswith(ARRAY_TOPIC_PREFIX)]
        messages = reader.iter_decoded_messages(
            topics=[*arrays, SOURCE_TOPIC, EVENTS_TOPIC], log_time_order=False  # file order
        )
        samples, poses, events = [], [], []
        for _, channel, message, m in messages:
            t = message.log_time
            if channel.topic == SOURCE_TOPIC:
                p = m.pose.position
                poses.append((t, p.x, p.y, p.z))
            elif channel.topic == EVENTS_TOPIC:
                events.append((t, m.kind, m.phase))
            else:
                samples.append((t, m.array_id, *m.gas, m.humidity, m.temperature))
    return Recording(
        trial=meta.get("scensory.trial") or {},
        rig=meta.get("scensory.rig"),
        samples=pd.DataFrame(samples, columns=["t", "array_id", *CHANNELS]),
        poses=pd.DataFrame(poses, columns=["t", "x", "y", "z"]),
        events=events,
    )


def align(samples: pd.DataFrame) -> pd.DataFrame:
    """One array's samples (file order) on the 100 ms grid: the first sample of a cell stands
    (later or out-of-order ones are dropped), runs of up to MAX_GAP_CELLS empty cells are
    interpolated linearly, longer runs start a new segment."""
    cell = samples["t"] // GRID_NS
    first_in_cell = cell > cell.cummax().shift(fill_value=-1)
    kept = samples.loc[first_in_cell, CHANNELS].set_index(cell[first_in_cell].rename("cell"))
    segment = (kept.index.to_series().diff() - 1 > MAX_GAP_CELLS).cumsum()
    bounds = kept.index.to_series().groupby(segment.to_numpy()).agg(["min", "max"])
    cells = np.concatenate([np.arange(lo, hi + 1) for lo, hi in bounds.itertuples(index=False)])
    grid = kept.reindex(cells).interpolate(method="index")
    grid["interpolated"] = ~grid.index.isin(kept.index)
    grid["segment"] = np.repeat(np.arange(len(bounds)), bounds["max"] - bounds["min"] + 1)
    return grid.reset_index()


def smooth(grid: pd.DataFrame) -> pd.DataFrame:
    """Trailing mean then Savitzky-Golay on each gas channel, per segment, into the FILTERED
    columns; segments shorter than the filter window are dropped and the rest renumbered."""
    sizes = grid.groupby("segment")["cell"].transform("size")
    grid = grid[sizes >= SAVGOL_WINDOW].copy()
    grid["segment"] = grid.groupby("segment").ngroup()
    filtered = [
        savgol_filter(rows.rolling(MEAN_SAMPLES, min_periods=1).mean(), SAVGOL_WINDOW, 2, axis=0)
        for _, rows in grid.groupby("segment")[GAS]
    ]
    grid[FILTERED] = np.concatenate(filtered) if filtered else np.empty((0, len(GAS)))
    return grid


def baseline(grid: pd.DataFrame, present_cell: int) -> pd.Series | None:
    """Mean filtered gas over the BASELINE_CELLS cells just before `present`, or None if they
    are not all there. Kept segments are more than MAX_GAP_CELLS apart, so five consecutive cells
    that all exist lie in one segment (the Rust rule `first + 5 <= present_cell <= first + len`)."""
    before = grid[grid["cell"].between(present_cell - BASELINE_CELLS, present_cell - 1)]
    if len(before) < BASELINE_CELLS:
        return None
    return before[FILTERED].mean()


def phase_spans(events: list) -> list:
    """(start, end, phase) from the events: a `phase_start` opens a span and closes the open one,
    a `phase_end` closes the open one; events of unknown phases are ignored."""
    spans, open_span = [], None
    for t, kind, phase in events:
        if phase not in PHASES or kind not in ("phase_start", "phase_end"):
            continue
        if open_span is not None:
            spans.append((open_span[0], t, open_span[1]))
        open_span = (t, phase) if kind == "phase_start" else None
    if open_span is not None:
        spans.append((open_span[0], NO_END_NS, open_span[1]))
    return spans


def phase_at(times: np.ndarray, spans: list) -> np.ndarray:
    """The phase in force at each time (the last span holding it), None outside every span."""
    phase = np.full(len(times), None, dtype=object)
    for start, end, name in spans:
        phase[(times >= start) & (times < end)] = name
    return phase


def nearest_pose(times: np.ndarray, poses: pd.DataFrame) -> np.ndarray:
    """The source position nearest in time to each time (ties to the earlier pose); NaN where the
    recording has no poses."""
    if poses.empty:
        return np.full((len(times), 3), np.nan)
    pt = poses["t"].to_numpy()
    after = np.searchsorted(pt, times, side="left")
    before = after - 1
    has_after = after < len(pt)
    after_c = np.minimum(after, len(pt) - 1)
    before_c = np.maximum(before, 0)
    take_before = (before >= 0) & (
        ~has_after | (times - pt[before_c] <= pt[after_c] - times)
    )
    return poses[["x", "y", "z"]].to_numpy()[np.where(take_before, before_c, after_c)]


def preprocess(rec: Recording) -> tuple[pd.DataFrame, bool]:
    """All usable arrays of a trial as one frame, and whether every array of the rig is usable.
    Raises ValueError when the trial has no `present` phase."""
    spans = phase_spans(rec.events)
    present = next((s for s, _, p in spans if p == "present"), None)
    if present is None:
        raise ValueError("no `present` phase: the trial never presented its sample")
    present_cell = present // GRID_NS
    by_array = dict(tuple(rec.samples.groupby("array_id", sort=False)))
    frames = []
    for info in rec.rig["arrays"]:
        samples = by_array.get(info["id"])
        if samples is None:
            continue
        grid = smooth(align(samples))
        base = baseline(grid, present_cell)
        if base is None:
            continue
        grid[FILTERED] -= base
        grid.insert(0, "array_id", info["id"])
        frames.append(grid)
    if not frames:
        return pd.DataFrame(columns=FRAME_COLUMNS), False
    frame = pd.concat(frames, ignore_index=True)
    frame["time"] = frame["cell"] * GRID_NS
    times = frame["time"].to_numpy()
    frame["phase"] = phase_at(times, spans)
    frame[POSE] = nearest_pose(times, rec.poses)
    return frame, len(frames) == len(rec.rig["arrays"])


def load_trial(path: Path, splits: dict, seen: dict) -> Trial:
    """Reads and preprocesses one file; ValueError (or a reader error) if it cannot be used.
    `seen` maps the trial ids read so far to their files."""
    rec = read_recording(path)
    trial_id, species = rec.trial.get("trial_id"), rec.trial.get("species")
    if not trial_id or not species or rec.rig is None:
        raise ValueError("no scensory.trial / scensory.rig metadata (trial_id, species, rig)")
    if trial_id in seen:
        raise ValueError(f"trial {trial_id} is already in {seen[trial_id]}")
    seen[trial_id] = path
    frame, all_usable = preprocess(rec)
    return Trial(
        trial_id=trial_id,
        day=int(rec.trial.get("day") or 0),
        species=species,
        sample=rec.trial.get("sample_id", ""),
        split=splits.get(trial_id, "train"),
        rig=rec.rig,
        frame=frame,
        arrays_usable=all_usable,
    )


def positive_shift(trials: list) -> np.ndarray:
    """max(0, -min) of each gas channel over the training split's samples."""
    train = [t.frame[FILTERED] for t in trials if t.split == "train" and not t.frame.empty]
    if not train:
        return np.zeros(len(GAS))
    return np.maximum(0.0, -pd.concat(train).min().to_numpy(dtype=float))


def bearing(xy: np.ndarray) -> np.ndarray:
    """atan2(y, x) in (-pi, pi]."""
    phi = np.arctan2(xy[..., 1], xy[..., 0])
    return np.where(phi <= -np.pi, np.pi, phi)


def passes_boundary(phi: np.ndarray) -> np.ndarray:
    """More than BOUNDARY_RAD from every axis (which also rules out bearings in no bin)."""
    r = np.fmod(np.abs(phi), np.pi / 2)
    return np.isfinite(phi) & (np.minimum(r, np.pi / 2 - r) > BOUNDARY_RAD)


def direction_bin(phi: np.ndarray) -> np.ndarray:
    """Bin index: 0 (90, 180), 1 (0, 90), 2 (-180, -90), 3 (-90, 0) deg; only for bearings that
    pass the boundary filter."""
    return np.select([phi > np.pi / 2, phi > 0, phi < -np.pi / 2], [0, 1, 2], 3).astype(np.uint8)


def present_starts(phase: np.ndarray, stride: int) -> np.ndarray:
    """Starts (0, stride, ...) of the WINDOW-long runs of rows that are all in `present`."""
    starts = np.arange(0, len(phase) - WINDOW + 1, stride)
    csum = np.concatenate([[0], np.cumsum(phase == "present")])
    return starts[csum[starts + WINDOW] - csum[starts] == WINDOW]


def is_stable(times: np.ndarray, positions: np.ndarray, end: int) -> bool:
    """Every two positions in the STABLE_NS ending at row `end` lie less than the tolerance
    apart, and the series reaches that far back."""
    t_start = times[end] - STABLE_NS
    if t_start < 0 or times[0] > t_start:
        return False
    span = positions[np.searchsorted(times[: end + 1], t_start, side="left") : end + 1]
    if not np.isfinite(span).all():
        return False
    return len(span) < 2 or pdist(span).max() < STABLE_TOLERANCE_M


def features(frame: pd.DataFrame, shift: np.ndarray) -> np.ndarray:
    """Rows x 9 float32: filtered and shifted gas, raw humidity and temperature."""
    values = frame[FEATURES].to_numpy(dtype=float)
    values[:, : len(GAS)] += shift
    return values.astype(np.float32)


def single_windows(trial: Trial, stride: int, shift: np.ndarray) -> pd.DataFrame:
    """The kept single-array windows of one trial, labelled in each array's frame."""
    rows = []
    for array_id, rows_a in trial.frame.groupby("array_id", sort=False):
        info = next(a for a in trial.rig["arrays"] if a["id"] == array_id)
        centre = np.asarray(info["position_m"], dtype=float)
        c, s = np.cos(-info["yaw_rad"]), np.sin(-info["yaw_rad"])
        for _, seg in rows_a.groupby("segment"):
            times = seg["time"].to_numpy()
            positions = seg[POSE].to_numpy()
            d = positions - centre
            local = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]])
            distance = np.linalg.norm(d, axis=1)
            feats = features(seg, shift)
            for start in present_starts(seg["phase"].to_numpy(), stride):
                end = start + WINDOW - 1
                if not is_stable(times, positions, end):
                    continue
                mean_local = local[start : end + 1].mean(axis=0)
                mean_distance = distance[start : end + 1].mean()
                phi = bearing(mean_local)
                in_band = DISTANCE_BAND_M[0] < mean_distance < DISTANCE_BAND_M[1]
                if not in_band or not passes_boundary(phi):
                    continue
                rows.append({
                    "array_id": array_id,
                    "start_time": times[start],
                    "end_time": times[end],
                    "features": feats[start : end + 1].ravel(),
                    "bin": direction_bin(phi),
                    "bearing_rad": float(phi),
                    "distance_m": distance[end],
                    "mean_distance_m": mean_distance,
                    "local_x_m": mean_local[0],
                    "local_y_m": mean_local[1],
                    "local_z_m": mean_local[2],
                    **dict(zip(POSE, positions[end])),
                })
    windows = pd.DataFrame(rows)
    if not windows.empty:
        ids = [f"{trial.trial_id}/a{a}/{i:05}" for i, a in enumerate(windows["array_id"])]
        windows.insert(0, "window_id", ids)
    return windows


def multi_windows(trial: Trial, stride: int, shift: np.ndarray) -> pd.DataFrame:
    """The kept multi-array windows of one trial (only if every rig array is usable): WINDOW
    consecutive cells that every array has, all in `present`, binned in `bed` about the testbed
    centre. Features are time x array (in the rig's order) x channel."""
    if not trial.arrays_usable:
        return pd.DataFrame()
    ids = [a["id"] for a in trial.rig["arrays"]]
    frame = trial.frame
    per_cell = frame.groupby("cell")["array_id"].size()
    common = per_cell.index.to_numpy()[per_cell.to_numpy() == len(ids)]
    wide = pd.DataFrame(features(frame, shift), columns=FEATURES, index=frame.index)
    wide[["cell", "array_id"]] = frame[["cell", "array_id"]]
    wide = wide.pivot(index="cell", columns="array_id", values=FEATURES).swaplevel(axis=1)
    wide = wide.reindex(index=common, columns=pd.MultiIndex.from_product([ids, FEATURES]))
    feats = wide.to_numpy(dtype=np.float32)
    by_cell = frame.drop_duplicates("cell").set_index("cell").loc[common]
    phase, positions = by_cell["phase"].to_numpy(), by_cell[POSE].to_numpy()
    lx, ly, _ = trial.rig["testbed_m"]
    rel = positions - np.array([lx / 2, ly / 2, 0.0])
    run = np.cumsum(np.diff(common, prepend=common[:1] - 2) != 1)
    rows = []
    for r in np.unique(run):
        at = np.flatnonzero(run == r)
        for start in at[0] + present_starts(phase[at], stride):
            window = slice(start, start + WINDOW)
            if not np.isfinite(positions[window]).all():
                continue
            phi = bearing(rel[window].mean(axis=0))
            if not passes_boundary(phi):
                continue
            end = start + WINDOW - 1
            rows.append({
                "start_time": common[start] * GRID_NS,
                "end_time": common[end] * GRID_NS,
                "features": feats[window].ravel(),
                "bin": direction_bin(phi),
                "bearing_rad": float(phi),
                "distance_m": np.linalg.norm(rel[end]),
                **dict(zip(POSE, positions[end])),
            })
    windows = pd.DataFrame(rows)
    if not windows.empty:
        windows.insert(0, "window_id", [f"{trial.trial_id}/m/{i:05}" for i in range(len(windows))])
    return windows


def timestamps(ns) -> pa.Array:
    return pa.array(np.asarray(ns, dtype=np.int64), pa.timestamp("ns", tz="UTC"))


def fixed_list(values: np.ndarray, width: int) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.astype(np.float32).ravel()), width)


def samples_table(trial: Trial) -> pa.Table:
    """The aligned series; gas before the shift, as in the Rust `samples` table."""
    f = trial.frame
    return pa.table({
        "trial_id": pa.array([trial.trial_id] * len(f), pa.string()),
        "array_id": pa.array(f["array_id"].to_numpy(dtype=np.uint8)),
        "segment": pa.array(f["segment"].to_numpy(dtype=np.uint32)),
        "time": timestamps(f["time"]),
        "phase": pa.array(f["phase"], pa.string(), from_pandas=True),
        "interpolated": pa.array(f["interpolated"].to_numpy(dtype=bool)),
        "raw": fixed_list(f[CHANNELS].to_numpy(dtype=float), len(CHANNELS)),
        "gas": fixed_list(f[FILTERED].to_numpy(dtype=float), len(GAS)),
        **{c: pa.array(f[c].to_numpy(dtype=float), from_pandas=True) for c in POSE},
    })


def windows_table(trial: Trial, windows: pd.DataFrame, width: int) -> pa.Table:
    n = len(windows)
    keys = {
        "window_id": pa.array(windows["window_id"], pa.string()),
        "trial_id": pa.array([trial.trial_id] * n, pa.string()),
        "day": pa.array([trial.day] * n, pa.uint32()),
    }
    if "array_id" in windows:
        keys["array_id"] = pa.array(windows["array_id"].to_numpy(dtype=np.uint8))
    labels = [c for c in windows if c not in (*keys, "start_time", "end_time", "features", "bin")]
    return pa.table({
        **keys,
        "species": pa.array([trial.species] * n, pa.string()),
        "sample": pa.array([trial.sample] * n, pa.string()),
        "start_time": timestamps(windows["start_time"]),
        "end_time": timestamps(windows["end_time"]),
        "features": fixed_list(np.stack(windows["features"]), width),
        "bin": pa.array(windows["bin"].to_numpy(dtype=np.uint8)),
        **{c: pa.array(windows[c].to_numpy(dtype=float)) for c in labels},
    })


def write(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="zstd")


def run(recordings: Path, splits: dict, out: Path, stride: int) -> dict:
    """The whole build; returns the summary line's fields (without timings)."""
    files = sorted(p for p in recordings.iterdir() if p.suffix == ".mcap" and p.is_file())
    trials, seen = [], {}
    for path in files:
        try:
            trials.append(load_trial(path, splits, seen))
        except Exception as e:  # any file that cannot be used is reported and skipped
            print(f"skipped {path}: {type(e).__name__}: {e}", file=sys.stderr)
    shift = positive_shift(trials)
    for table in ("samples", "windows_single", "windows_multi"):
        shutil.rmtree(out / table, ignore_errors=True)
    present_splits = [s for s in SPLITS if any(t.split == s for t in trials)]
    counts = {t: dict.fromkeys(present_splits, 0) for t in ("windows_single", "windows_multi")}
    for trial in trials:
        path = out / "samples" / f"trial_id={trial.trial_id}" / "part-0.parquet"
        write(samples_table(trial), path)
        for name, cut, width in (
            ("windows_single", single_windows, WINDOW * len(CHANNELS)),
            ("windows_multi", multi_windows, WINDOW * len(trial.rig["arrays"]) * len(CHANNELS)),
        ):
            windows = cut(trial, stride, shift)
            counts[name][trial.split] += len(windows)
            if not windows.empty:
                path = out / name / f"split={trial.split}" / f"part-{trial.trial_id}.parquet"
                write(windows_table(trial, windows, width), path)
    return {
        "trials": len(trials),
        "samples": sum(len(t.frame) for t in trials),
        "input_bytes": sum(p.stat().st_size for p in files),
        **counts,
        "shift": [float(x) for x in shift],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=Path, required=True, help="folder of .mcap files")
    parser.add_argument("--splits", type=Path, required=True, help="JSON trial -> split file")
    parser.add_argument("--out", type=Path, required=True, help="folder for the Parquet tables")
    parser.add_argument("--stride", type=int, default=10, help="grid samples between window starts")
    args = parser.parse_args()
    if args.stride < 1:
        parser.error("--stride must be at least 1")
    splits = json.loads(args.splits.read_text())["trials"]
    if unknown := {s for s in splits.values() if s not in SPLITS}:
        parser.error(f"{args.splits}: unknown splits {sorted(unknown)} (known: {SPLITS})")
    start = time.perf_counter()
    result = run(args.recordings, splits, args.out, args.stride)
    seconds = time.perf_counter() - start
    print(json.dumps({
        "tool": "pandas+scipy",
        "trials": result["trials"],
        "samples": result["samples"],
        "input_bytes": result["input_bytes"],
        "seconds": seconds,
        "samples_per_s": result["samples"] / seconds,
        "mb_per_s": result["input_bytes"] / 1e6 / seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "windows_single": result["windows_single"],
        "windows_multi": result["windows_multi"],
        "shift": result["shift"],
    }))


if __name__ == "__main__":
    main()
