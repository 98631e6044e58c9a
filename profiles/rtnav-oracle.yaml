# The ceiling of the agent's own logic: RTNav with the `semantic` detector (the simulator's masks
# degraded by a noise model) and the `oracle` VLM (answers from ground truth with a set accuracy and
# a latency model): both STAND-INS, for experiments that emulate a large VLM on a GPU.
#   python -m pipeline run profiles/rtnav-oracle.yaml --episodes data/objectnav/val_mini/val_mini.json.gz
extends: rtnav.yaml
# lockstep: the stand-ins' step times as measured here (docs/results/agent-oracle); the oracle's
# answers keep its own latency model (its `median_ms`, `sigma`), so `--set stages.vlm.latency.fixed_ms=3000`
# emulates a slower VLM.
stages:
  detector:
    params: {backend: {name: semantic}}
    latency: {lognormal: {median_ms: 10, sigma: 0.36, floor_ms: 5}}
  mapper:
    latency: {lognormal: {median_ms: 46, sigma: 0.3, floor_ms: 20}}
  vlm:
    params: {backend: {name: oracle}}
    latency: null
  planner:
    # the paper's thresholds, for a confident VLM; the synonyms step against the semantic detector's labels
    # the oracle stand-in verifies (calibration set: precision 0.99, recall 0.97 at 0.9)
    params: {policy: {verifier: {name: vlm}, accept_p_yes: 0.9, reject_p_yes: 0.5}, synonyms: true}
