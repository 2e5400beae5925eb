# A pose with a stamp and frame.
std_msgs/Header header
Pose pose
