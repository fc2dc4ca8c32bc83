builtin_interfaces/Time timestamp
string frame_id
geometry_msgs/Pose[] poses
