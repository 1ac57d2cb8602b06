"""The layout of ``/<follower>/formation_state`` (std_msgs/Float64MultiArray), without ROS imports,
so that recordings can be analysed where ROS is not installed."""

STATE_LABEL = "snpd.formation_state.v1"
STATE_FIELDS = (
    "t", "stamp", "valid",
    "leader_x", "leader_y", "leader_theta", "follower_x", "follower_y", "follower_theta",
    "leader_v", "leader_w", "e_x", "e_y",
    "w1_x", "w2_x", "w1_y", "w2_y",
    "P11_x", "P12_x", "P22_x", "P11_y", "P12_y", "P22_y",
    "u_x", "u_y", "v_raw", "w_raw", "v", "w", "saturated",
)
