# RTNav with the look verifier: candidates are accepted by the detector's second, closer look (the
# `looker` stage, stages.verify: the candidate's best view cropped around its expanded box and
# re-detected at the reference runner's full 512 x 512 input), the CPU STAND-IN for "the VLM looks at
# the crop". The VLM (Gemma 3 270M, as rtnav.yaml) still chooses the frontiers. `--set
# stages.planner.params.policy.verifier.name=both` asks the VLM too, after the look accepts: the pair
# calibrated is look 0.257 then p_yes 0.596 (add --set stages.planner.params.policy.accept_p_yes=0.596:
# Gemma then accepts nearly all, so `both` is the look); at the inherited 0.71 its recall is 0.19.
#   python -m pipeline run profiles/rtnav-look.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3
extends: rtnav.yaml
channels:
  look_scores: {kind: slot, meta_max: 4096}  # every object looked at this episode (at most 32: < 3 KB)
stages:
  looker:
    impl: stages.verify.stage:LookerStage
    trigger: objects
    # a look is one reference run (~0.3 s alone on this machine); niced under a loaded machine it waited
    # up to 14 s, and a stage silent for 20 budgets is taken as hung: 2 s (hung after 40 s)
    budget_ms: 2000
    threads: 1
    reads: [objects]
    writes: [look_scores]
    # niced: the detector, the control loop and the sim first; at most one look a second: with the looker
    # at its busiest the detector's blind-gap p95 rose 1.01x (median of 3 pairs on the 2 vCPU EPYC at
    # 5e01120; docs/agent.md, "The look": the blind gap)
    params: {look: {runner: reference}, nice: 10, min_interval_s: 1.0}
    restart: {policy: on-failure, max: 3, backoff_s: 0.5, on_give_up: stop}
  planner:
    reads: [state, frontiers, objects, nav_status, vlm_answers, look_scores]
    # the look's accept, calibrated by `python -m stages.planning.calibrate` on the candidates of this
    # graph's runner (auto-512; docs/results/calibration-512: precision 0.91 [0.85, 0.94], recall 0.66);
    # its reject is the policy's default (stages/planning/policy.py: LookVerifier, 0.02; the default
    # accept 0.177 was chosen on fast-320's candidates)
    params: {policy: {verifier: {name: look, accept: 0.257}}}
