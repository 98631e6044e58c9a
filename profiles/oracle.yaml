# The oracle agent (it is handed the true shortest path: the benchmark's sanity check and upper
# bound) driving the embedded simulator under the supervisor. Sized for a 2-core machine:
# 160x120 RGB-D at 10 Hz; the world itself steps at 30 Hz.
#   python -m pipeline run profiles/oracle.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3
clock: real
channels:  # arrays from the writers' ports (the camera's H and W: the sim's width and height)
  cmd: {kind: slot, meta_max: 256}
  state: {kind: slot, meta_max: 512}
  obs: {kind: slot, meta_max: 1024}
  oracle_path:
    kind: slot
    meta_max: 256
    arrays:  # P = 256 points at most
      path: {dtype: float64, shape: [256, 2]}
stages:
  sim:
    impl: stages.sim.stage:SimStage
    rate_hz: 30
    budget_ms: 30
    reads: [cmd]
    writes: [state, obs, oracle_path]
    params: {width: 160, height: 120, camera_hz: 10, agent: oracle}
  oracle:
    impl: stages.oracle.stage:OracleStage
    trigger: state
    budget_ms: 10
    reads: [state, oracle_path]
    writes: [cmd]
