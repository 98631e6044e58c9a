# The synchronous LLM-guided baseline on RTNav's modules (the seed paper's Table I agents: Trihelper,
# BeliefMapNav): observe, think, then act, ONE discrete action per loop, the robot standing while it
# thinks. Each loop: the detector on the one frame taken after the last action finished, the mapper
# folds that frame (map and detections), the planner decides on it and BLOCKS on the VLM's `choose`
# and `verify` answers, the path is planned on that frame's map, nav sends one MoveForward 0.25 m /
# Turn 30 deg (IDLE when there is nothing to do). Every stage is triggered by its predecessor's
# output and acts on that frame (frame ids checked: `*_frame_mismatches` in episodes.jsonl).
# `sync`: the world waits for each action (the synchronous agent exactly); `real`: it runs at 30 Hz
# while the loop thinks. docs/agent.md: synchronous baselines.
#   python -m pipeline run profiles/sequential-vlm.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3 --clock sync
extends: rtnav.yaml
stages:
  sim:
    params: {agent: sequential-vlm, cmd_timeout_s: null}  # discrete actions: no velocity watchdog
  detector:
    params: {after_action: true}
  mapper:
    trigger: detections
    reads: [detections, obs]  # obs: only its RGB, kept for the candidates' best views (the VLM's pictures)
    params: {fold: detections}
  planner:
    rate_hz: 30  # a timer, so that a blocked decision sees the answers come in
    # timers on the world's time (sync counts actions); the VLM verifies (Gemma at its calibrated 0.71)
    params: {per_frame: true, blocking: true, policy_clock: sim, policy: {verifier: {name: vlm}}}
  path:
    trigger: goal
    params: {per_frame: true}
  nav:
    trigger: path
    params: {executor: {name: discrete, per_frame: true}}
