"""The ROS 2 bridge: a robot's camera and odometry in, velocity commands and the agent's map, goal and path out.

`convert` (message conversion and validation), `sync` (stamp pairing) and `drops` are pure;
`node` runs an rclpy node in its own thread; `stage` is the agent's side (the bridge in place of the
simulator), `sim_bridge` the simulator's side (the embedded sim as a ROS 2 robot). docs/ros2.md.
"""
