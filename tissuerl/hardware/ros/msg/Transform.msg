# geometry_msgs/Transform
Vector3 translation
Quaternion rotation
