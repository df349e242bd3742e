//! `ros2msg` schema texts with every dependency, as `ros2 bag record` stores them.

/// `sensor_msgs/msg/PointCloud2` with `std_msgs/Header`, `builtin_interfaces/Time` and
/// `sensor_msgs/PointField`.
pub const POINTCLOUD2_SCHEMA: &str = concat!(
    "# This message holds a collection of N-dimensional points, which may\n",
    "# contain additional information such as normals, intensity, etc.\n",
    "std_msgs/Header header\n",
    "uint32 height\n",
    "uint32 width\n",
    "PointField[] fields\n",
    "bool    is_bigendian\n",
    "uint32  point_step\n",
    "uint32  row_step\n",
    "uint8[] data\n",
    "bool is_dense\n",
    "\n",
    "================================================================================\n",
    "MSG: std_msgs/Header\n",
    "builtin_interfaces/Time stamp\n",
    "string frame_id\n",
    "\n",
    "================================================================================\n",
    "MSG: builtin_interfaces/Time\n",
    "int32 sec\n",
    "uint32 nanosec\n",
    "\n",
    "================================================================================\n",
    "MSG: sensor_msgs/PointField\n",
    "uint8 INT8    = 1\n",
    "uint8 UINT8   = 2\n",
    "uint8 INT16   = 3\n",
    "uint8 UINT16  = 4\n",
    "uint8 INT32   = 5\n",
    "uint8 UINT32  = 6\n",
    "uint8 FLOAT32 = 7\n",
    "uint8 FLOAT64 = 8\n",
    "string name\n",
    "uint32 offset\n",
    "uint8  datatype\n",
    "uint32 count\n",
);

/// `tf2_msgs/msg/TFMessage` with every message it uses.
pub const TFMESSAGE_SCHEMA: &str = concat!(
    "geometry_msgs/TransformStamped[] transforms\n",
    "\n",
    "================================================================================\n",
    "MSG: geometry_msgs/TransformStamped\n",
    "std_msgs/Header header\n",
    "string child_frame_id\n",
    "Transform transform\n",
    "\n",
    "================================================================================\n",
    "MSG: std_msgs/Header\n",
    "builtin_interfaces/Time stamp\n",
    "string frame_id\n",
    "\n",
    "================================================================================\n",
    "MSG: builtin_interfaces/Time\n",
    "int32 sec\n",
    "uint32 nanosec\n",
    "\n",
    "================================================================================\n",
    "MSG: geometry_msgs/Transform\n",
    "Vector3 translation\n",
    "Quaternion rotation\n",
    "\n",
    "================================================================================\n",
    "MSG: geometry_msgs/Vector3\n",
    "float64 x\n",
    "float64 y\n",
    "float64 z\n",
    "\n",
    "================================================================================\n",
    "MSG: geometry_msgs/Quaternion\n",
    "float64 x 0\n",
    "float64 y 0\n",
    "float64 z 0\n",
    "float64 w 1\n",
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_name_every_dependency_once() {
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "sensor_msgs/PointField",
        ] {
            assert_eq!(
                POINTCLOUD2_SCHEMA.matches(&format!("MSG: {dep}\n")).count(),
                1,
                "{dep}"
            );
        }
        for dep in [
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ] {
            assert_eq!(
                TFMESSAGE_SCHEMA.matches(&format!("MSG: {dep}\n")).count(),
                1,
                "{dep}"
            );
        }
    }
}
