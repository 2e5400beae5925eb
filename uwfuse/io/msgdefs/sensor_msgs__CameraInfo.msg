# Calibration of a pinhole camera: intrinsics k, distortion d (model plumb_bob = OpenCV
# k1 k2 p1 p2 k3), rectification r and projection p.
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
RegionOfInterest roi
