# One ping of an imaging sonar. Sonar frame: X along the centre of the fan (forward),
# Z down. beam_directions holds a unit vector per beam in that frame; ranges the centre
# of each range bin (m); image the intensities, range-major.
std_msgs/Header header

PingInfo ping_info

geometry_msgs/Vector3[] beam_directions

float32[] ranges

SonarImageData image
