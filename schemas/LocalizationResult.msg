# logproc/msg/LocalizationResult: the outcome of localizing one mission frame.
# One message per input frame, localized or not, on /logproc/localization.
# header.stamp = the source image's header.stamp (its MCAP log_time is the message's log_time);
# header.frame_id = "map".

uint8 STATUS_FAILED=0
uint8 STATUS_ANCHOR=1
uint8 STATUS_TEMPORAL=2
uint8 STATUS_REFINED=3

std_msgs/Header header
# One of the STATUS_* constants; status_name is its lower-case name ("anchor", ...).
uint8 status
string status_name
# The pipeline stage that produced this result ("global_match", "temporal", "refine", ...).
string stage
# Index of the frame among the mission frames logproc read (0-based, after decimation).
uint32 frame_index
# Inliers of the final pose estimate, and the 2D-3D correspondences it was estimated from.
uint32 num_inliers
uint32 num_matches
# The pose is world_from_cam of the camera optical frame (OpenCV axes) in frame "map";
# it is meaningful only when has_pose is true (status != STATUS_FAILED).
bool has_pose
geometry_msgs/Pose pose
# frame_id of the source image (the child frame of the /tf transform).
string camera_frame_id
# Covariance of the pose: 6x6 row-major in geometry_msgs/PoseWithCovariance order (x, y, z
# in "map", then rotations about its x, y, z axes); meaningful only when has_covariance.
bool has_covariance
float64[36] covariance
