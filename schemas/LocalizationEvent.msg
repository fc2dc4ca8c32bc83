# logproc/msg/LocalizationEvent: a stretch of consecutive mission frames without a pose.
# One message per stretch on /logproc/events; its MCAP log_time is the first frame's.
# header.stamp = start; header.frame_id = "map".

std_msgs/Header header
# header.stamp of the stretch's first and last frame (equal for a single frame).
builtin_interfaces/Time start
builtin_interfaces/Time end
# Frame indices as in LocalizationResult.frame_index, and how many frames the stretch holds.
uint32 first_frame_index
uint32 last_frame_index
uint32 num_frames
# What happened ("localization_failed") and why, in words.
string kind
string reason
