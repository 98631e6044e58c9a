# sequential-light.yaml on the `semantic` STAND-IN detector (rtnav-oracle.yaml's), for the eval beside
# RTNav's stand-in agent. Its min_score stays CenterNet's calibrated 0.424, one for every category (not
# CenterNet's per-category ones or vetoes): the stand-in's scores were not calibrated (its false positives score
# 0.05-0.6, its true detections their detection probability).
#   python -m pipeline run profiles/sequential-light-oracle.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3 --clock sync
extends: sequential-light.yaml
stages:
  detector:
    params: {backend: {name: semantic}}
    latency: {lognormal: {median_ms: 10, sigma: 0.36, floor_ms: 5}}
  planner:
    params: {policy: {verifier: {by_category: null, veto: null}}}
  mapper:
    latency: {lognormal: {median_ms: 46, sigma: 0.3, floor_ms: 20}}
