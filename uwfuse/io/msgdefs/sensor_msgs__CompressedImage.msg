# A compressed image; format is e.g. "png" or "jpeg".
std_msgs/Header header
string format
uint8[] data
