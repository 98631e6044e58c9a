# sequential-vlm.yaml on rtnav-oracle.yaml's STAND-INS (the `semantic` detector, the `oracle` VLM with its
# 800 ms median latency model), so that the synchronous baseline and RTNav's stand-in agent compare on
# the same modules and the same emulated GPU VLM (the eval on `test`: docs/evaluation.md).
#   python -m pipeline run profiles/sequential-vlm-oracle.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3 --clock sync
extends: sequential-vlm.yaml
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
    params: {policy: {verifier: {name: vlm}, accept_p_yes: 0.9, reject_p_yes: 0.5}, synonyms: true}
