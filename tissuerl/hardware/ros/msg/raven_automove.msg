# raven_2/raven_automove (robot subscribes on /raven_automove with queue 1).
# tf_incr[arm].translation: increment of the desired position in microns (the robot truncates
# with int()); tf_incr[arm].rotation: applied only when not the identity; always send w = 1.
# del_pos is ignored by r2_control.
Header hdr
int32[6] del_pos
geometry_msgs/Transform[2] tf_incr
