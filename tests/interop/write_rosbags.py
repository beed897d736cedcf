"""Writes ROS 2 bags the way the paper's lab code recorded them, with the PyPI `rosbags` writer:
one std_msgs/msg/Float32 topic per channel of one array (/A0_sensor_data .. /A6_sensor_data,
/Hum_sensor_data, /Temp_sensor_data) at 10 Hz, each bag a folder (`NAME/NAME.mcap` beside
`metadata.yaml`), nested one level below OUT/bags as a lab's archive is.

    python3 write_rosbags.py OUT N SECONDS

writes N bags in MCAP storage, OUT/bags/day-D/paper-K/ (K = 0..N-1, D = K // 2 + 1; species
`black` for even K, `white` for odd K, whose gas levels differ), and one bag in SQLite storage,
OUT/db3/paper-db3/, and prints one JSON line per MCAP bag: {"bag", "species", "day"}.
"""

import json
import math
import sys
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TOPICS = [f"/A{i}_sensor_data" for i in range(7)] + ["/Hum_sensor_data", "/Temp_sensor_data"]
START_NS = 1_765_000_000_000_000_000


def write_bag(path: Path, storage, seconds: float, level: float, phase: float) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "std_msgs/msg/Float32"
    float32 = store.types[msgtype]
    with Writer(path, version=8, storage_plugin=storage) as writer:
        conns = [writer.add_connection(t, msgtype, typestore=store) for t in TOPICS]
        for tick in range(int(seconds * 10)):
            t_ns = START_NS + tick * 100_000_000
            s = tick / 10.0
            for i, conn in enumerate(conns):
                if i < 7:
                    # A response rising after the presentation, its level by species and channel.
                    value = 0.2 + level * (1 + i / 7) * (1 - math.exp(-s / 8)) + 0.05 * math.sin(
                        s + phase + i
                    )
                elif i == 7:
                    value = 45.0 + math.sin(s / 5)
                else:
                    value = 23.5
                writer.write(conn, t_ns, store.serialize_cdr(float32(data=value), msgtype))


def main() -> None:
    out, n, seconds = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    for k in range(n):
        species = "black" if k % 2 == 0 else "white"
        day = k // 2 + 1
        bag = out / "bags" / f"day-{day}" / f"paper-{k}"
        bag.parent.mkdir(parents=True, exist_ok=True)
        write_bag(bag, StoragePlugin.MCAP, seconds, 1.0 if species == "black" else 2.5, k * 0.7)
        print(json.dumps({"bag": f"paper-{k}", "species": species, "day": day}))
    (out / "db3").mkdir(parents=True, exist_ok=True)
    write_bag(out / "db3" / "paper-db3", StoragePlugin.SQLITE3, 2.0, 1.0, 0.0)


if __name__ == "__main__":
    main()
