"""ROS 2 message definitions (as rosbag2 stores them) for tests that write bags with mcap_ros2."""

T0 = 1_700_000_000_000_000_000  # ns, Unix time as rosbag2 writes it: the first frame's stamp

ROS_HEADER = """
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
"""
ROS_IMAGE = """std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""" + ROS_HEADER
ROS_COMPRESSED = """std_msgs/Header header
string format
uint8[] data
""" + ROS_HEADER
