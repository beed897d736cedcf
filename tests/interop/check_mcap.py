"""Decode every message of a Scensory recording with the stock Python readers (mcap +
mcap-ros2-support) and print a JSON summary for the Rust interop test to check."""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

path = sys.argv[1]
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    counts, last, monotonic, first_values = {}, {}, True, {}
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        t = channel.topic
        counts[t] = counts.get(t, 0) + 1
        if t in last and message.log_time < last[t]:
            monotonic = False
        last[t] = message.log_time
        if t not in first_values:
            if t.endswith("/sample"):
                first_values[t] = [decoded.array_id, decoded.seq, list(decoded.gas), decoded.humidity, decoded.temperature]
            elif t == "/tf_static":
                first_values[t] = [tr.child_frame_id for tr in decoded.transforms]
            elif t == "/scensory/events":
                first_values[t] = [decoded.kind, decoded.phase, decoded.waypoint]
            elif t == "/scensory/source/pose":
                first_values[t] = [decoded.pose.position.x, decoded.pose.position.y, decoded.pose.position.z]
            elif t == "/scensory/arm/joint_states":
                first_values[t] = list(decoded.name)
            elif t == "/scensory/perception/prediction":
                num = lambda v: None if math.isnan(v) else v
                first_values[t] = [decoded.array_id, decoded.species, num(decoded.species_probability),
                                   decoded.direction_bin, num(decoded.direction_probability), num(decoded.distance_m)]
    summary = reader.get_summary()
    metadata = {}
    for m in reader.iter_metadata():
        metadata[m.name] = json.loads(m.metadata["json"])
    attachments = [a.name for a in reader.iter_attachments()]
    profile = reader.get_header().profile
print(json.dumps({
    "profile": profile,
    "counts": counts,
    "monotonic": monotonic,
    "first": first_values,
    "metadata": metadata,
    "attachments": attachments,
    "chunks": len(summary.chunk_indexes),
}))
