//! The `ros2msg` schema texts of a recording's channels: each message definition followed by
//! its dependencies' definitions, separated by `====...` lines and `MSG: pkg/Type` headers, the
//! concatenated form that `ros2 bag record` writes, so Foxglove and `mcap-ros2-support` decode
//! every channel without our code.

const SEP: &str =
    "================================================================================\n";
const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

fn dep(name: &str, text: &str) -> String {
    format!("{SEP}MSG: {name}\n{text}")
}

/// `scensory_msgs/msg/ArraySample`.
pub fn array_sample() -> String {
    "builtin_interfaces/Time stamp\nuint8 array_id\nuint32 seq\nfloat32[7] gas\nfloat32 humidity\nfloat32 temperature\n"
        .to_string()
        + &dep("builtin_interfaces/Time", TIME)
}

/// `scensory_msgs/msg/Prediction`.
pub fn prediction() -> String {
    "builtin_interfaces/Time stamp\nuint8 array_id\nstring species\nfloat32 species_probability\nuint8 direction_bin\nfloat32 direction_probability\nfloat32 distance_m\n"
        .to_string()
        + &dep("builtin_interfaces/Time", TIME)
}

/// `nav_msgs/msg/OccupancyGrid`.
pub fn occupancy_grid() -> String {
    "std_msgs/Header header\nMapMetaData info\nint8[] data\n".to_string()
        + &dep("std_msgs/Header", HEADER)
        + &dep("builtin_interfaces/Time", TIME)
        + &dep(
            "nav_msgs/MapMetaData",
            "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
        )
        + &dep(
            "geometry_msgs/Pose",
            "Point position\nQuaternion orientation\n",
        )
        + &dep("geometry_msgs/Point", POINT)
        + &dep("geometry_msgs/Quaternion", QUATERNION)
}

/// `sensor_msgs/msg/JointState`.
pub fn joint_state() -> String {
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
        .to_string()
        + &dep("std_msgs/Header", HEADER)
        + &dep("builtin_interfaces/Time", TIME)
}

/// `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped() -> String {
    "std_msgs/Header header\nPose pose\n".to_string()
        + &dep("std_msgs/Header", HEADER)
        + &dep("builtin_interfaces/Time", TIME)
        + &dep(
            "geometry_msgs/Pose",
            "Point position\nQuaternion orientation\n",
        )
        + &dep("geometry_msgs/Point", POINT)
        + &dep("geometry_msgs/Quaternion", QUATERNION)
}

/// `scensory_msgs/msg/FanState`.
pub fn fan_state() -> String {
    "builtin_interfaces/Time stamp\nbool on\n".to_string() + &dep("builtin_interfaces/Time", TIME)
}

/// `scensory_msgs/msg/TrialEvent`.
pub fn trial_event() -> String {
    "builtin_interfaces/Time stamp\nstring trial_id\nstring kind\nstring phase\nint32 waypoint\nstring detail\n"
        .to_string()
        + &dep("builtin_interfaces/Time", TIME)
}

/// `std_msgs/msg/String`.
pub fn string() -> String {
    "string data\n".to_string()
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message() -> String {
    "geometry_msgs/TransformStamped[] transforms\n".to_string()
        + &dep(
            "geometry_msgs/TransformStamped",
            "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        )
        + &dep("std_msgs/Header", HEADER)
        + &dep("builtin_interfaces/Time", TIME)
        + &dep(
            "geometry_msgs/Transform",
            "Vector3 translation\nQuaternion rotation\n",
        )
        + &dep("geometry_msgs/Vector3", POINT)
        + &dep("geometry_msgs/Quaternion", QUATERNION)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_carry_their_dependencies() {
        let s = pose_stamped();
        assert!(s.starts_with("std_msgs/Header header\nPose pose\n"));
        for dep in [
            "MSG: std_msgs/Header",
            "MSG: builtin_interfaces/Time",
            "MSG: geometry_msgs/Pose",
            "MSG: geometry_msgs/Point",
            "MSG: geometry_msgs/Quaternion",
        ] {
            assert!(s.contains(dep), "{dep}");
        }
        assert_eq!(tf_message().matches("\nMSG: ").count(), 6);
    }
}
