"""balloon_sim_ros: ROS 2 (Jazzy) node, commander and demo around the ROS-free `solver` package.

Modules: node (the balloon_sim node), params (its parameters <-> SimConfig), messages
(BalloonState -> ROS messages), commander (timed scenario player), demo (balloon_demo),
cdr (numpy CDR for the big mesh marker), bag (rosbag2 MCAP recording).
Importing the package imports neither rclpy nor warp.
"""
__version__ = '0.1.0'
