# sequential-light.yaml on the `semantic` STAND-IN detector (rtnav-oracle.yaml's), for the eval beside
# RTNav's stand-in agent. Its min_score stays 0.424, the one CenterNet's `fast-320` calibrated, one for every
# category (not CenterNet's per-category ones or vetoes; not the 0.401 of auto-512's set, so that the stand-in
# evals already reported stay the same): the stand-in's scores were not calibrated (its false positives
# score 0.05-0.6, its true detections their detection probability).
#   python -m pipeline run profiles/sequential-light-oracle.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3 --clock sync
extends: sequential-light.yaml
stages:
  detector:
    params: {backend: {name: semantic}}
    latency: {lognormal: {median_ms: 10, sigma: 0.36, floor_ms: 5}}
  planner:
    params: {policy: {verifier: {min_score: 0.424, by_category: null, veto: null}}}
  mapper:
    latency: {lognormal: {median_ms: 46, sigma: 0.3, floor_ms: 20}}
