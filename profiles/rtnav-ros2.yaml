# The embedded simulator as a ROS 2 robot, driven by the agent through DDS: the sim-side bridge
# (stages.ros2.sim_bridge) publishes the sim's camera and odometry on the robot's topics and turns
# /cmd_vel (and /rtnav/stop) into the sim's commands; the agent's bridge (stages.ros2.stage, as in
# robot-ros2.yaml) takes them as from a robot. Only the privileged truth (for the `oracle` VLM
# stand-in) still goes by shared memory. The whole bridge, end to end, with no robot:
#   python -m pipeline run profiles/rtnav-ros2.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3
# DDS stays on this host with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (docs/ros2.md).
extends: rtnav.yaml
channels:  # the sim's own side of the bridge; arrays from the writers' ports
  sim_state: {kind: slot, meta_max: 512}
  sim_obs: {kind: slot, meta_max: 1024}
  sim_cmd: {kind: slot, meta_max: 256}
stages:
  sim:
    reads: {cmd: sim_cmd}
    writes: {state: sim_state, obs: sim_obs, truth: truth}
  sim_bridge:
    impl: stages.ros2.sim_bridge:SimBridgeStage
    trigger: state
    budget_ms: 20
    threads: 1
    reads: {state: sim_state, obs: sim_obs}
    writes: {cmd: sim_cmd}
    restart: {policy: never, on_give_up: stop}
  robot:
    impl: stages.ros2.stage:RobotBridgeStage
    rate_hz: 100
    budget_ms: 20
    threads: 1
    reads: [cmd, map, goal, path]
    writes: [state, obs]
    params: {width: 320, height: 240, stop_ends_run: false}  # the sim's camera and limits (the defaults)
    restart: {policy: never, on_give_up: stop}
