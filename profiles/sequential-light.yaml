# The synchronous light baseline (VLFM's shape) on RTNav's modules: the loop of sequential-vlm.yaml
# without the VLM. Frontiers by the distance-and-heading score alone, candidates verified by the
# detector alone (a confirmed object of the target's labels is accepted at once).
#   python -m pipeline run profiles/sequential-light.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3 --clock sync
extends: sequential-vlm.yaml
channels:
  vlm_requests: null
  vlm_answers: null
  truth: null
  queries: null
stages:
  vlm: null
  sim:
    writes: [state, obs]
    params: {agent: sequential-light}
  detector:
    reads: [obs]
  planner:
    rate_hz: null
    trigger: objects
    reads: [state, frontiers, objects, nav_status]
    writes: [goal]
    params:  # the detector's thresholds as RTNav's (rtnav.yaml): the same modules, the same rule
      blocking: false
      policy:
        verifier:
          name: detector
          min_score: 0.401
          by_category: {chair: 0.5, couch: 0.431, plant: 0.271, toilet: 0.461, tv: 0.55}
          veto: {chair: [bed, bench, couch], toilet: [couch, refrigerator, sink]}
        ask_choose: false
