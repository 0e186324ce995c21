# std_msgs/Header (ROS Noetic)
uint32 seq
time stamp
string frame_id
