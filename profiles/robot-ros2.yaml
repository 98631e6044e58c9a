# The RTNav agent on a ROS 2 robot: the bridge (stages/ros2) in place of the simulator. It takes the
# robot's RGB, aligned depth, CameraInfo and odometry, and sends Twist on /cmd_vel; the map, goal and
# path go out on /rtnav/map, /rtnav/goal, /rtnav/path. The target object comes as a param or on
# /rtnav/target (std_msgs/String, transient local); the run goes on until the agent's STOP,
# --duration or Ctrl-C. Nothing of the simulator is here (no episodes, metrics or privileged truth).
# docs/ros2.md has the topics, the QoS and the robot presets.
#   python -m pipeline run profiles/robot-ros2.yaml --set stages.robot.params.target=chair
#   python -m pipeline run profiles/robot-ros2.yaml --duration 600    # then: ros2 topic pub --once \
#       --qos-durability transient_local /rtnav/target std_msgs/msg/String "{data: chair}"
# The robot's limits and the camera's mounting are params. Presets (a starting point, conservative
# caps rather than the bases' maxima; measure the camera's height and pitch on your robot):
#   Stretch 3 (head D435i):  --set stages.robot.params.limits='{v_max: 0.25, w_max: 0.5, radius: 0.18}'
#                            --set stages.robot.params.camera='{height: 1.29, pitch_deg: -30}'
#   LoCoBot (Kobuki, D435):  --set stages.robot.params.limits='{v_max: 0.3, w_max: 0.8, radius: 0.18}'
#                            --set stages.robot.params.camera='{height: 0.58, pitch_deg: -20}'
extends: rtnav.yaml
channels:
  truth: null  # privileged: no robot has it
stages:
  sim: null
  robot:
    impl: stages.ros2.stage:RobotBridgeStage
    rate_hz: 100  # the step only takes what the rclpy thread paired: a fast timer is a short wait for obs
    budget_ms: 20  # the OccupancyGrid (1000 x 1000) once a second is the longest step
    threads: 1
    reads: [cmd, map, goal, path]
    writes: [state, obs]
    params:
      width: 640  # the camera's profile: RealSense colour and aligned depth at 640x480
      height: 480
      camera: {height: 1.29, pitch_deg: -30, min_depth: 0.3, max_depth: 5.0}  # Stretch 3's head (above)
      limits: {v_max: 0.25, w_max: 0.5, radius: 0.18}  # Stretch 3 (above)
    restart: {policy: on-failure, max: 3, backoff_s: 1.0, on_give_up: stop}
  vlm:
    reads: {truth: null}
