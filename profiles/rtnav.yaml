# The RTNav agent in the embedded simulator, one process per stage, sized for this 2-core machine:
# the world steps at 30 Hz and renders 320x240 RGB-D at 10 Hz; CenterNet (1 thread) detects on the
# newest frame when free; the mapper folds every frame and detection; the planner decides at 10 Hz
# and asks the VLM (Gemma 3 270M in process, which reads the words; the requests carry pictures for an
# image-capable `openai` backend) without waiting for it; the path stage plans
# by fast marching when needed (checked on every state), and nav follows its newest path on every state (30 Hz).
#   python -m pipeline run profiles/rtnav.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 3
# Variants without a copied file, e.g. the ceiling of the agent's own logic:
#   --set stages.vlm.params.backend=oracle --set stages.detector.params.backend=semantic (the obs channel
#   then carries the masks the semantic stand-in reads: see profiles/rtnav-oracle.yaml)
# `latency:` is each stage's step time under `--clock lockstep` (virtual time; pipeline/latency.py):
# lognormal fits of the step times the defaults run measured on this machine (docs/results/agent-rtnav:
# median = p50, sigma = ln(p95 / p50) / 1.645). The wall-clock clocks ignore it. `--set
# stages.S.latency={measured: true}` replays this machine's own times instead.
extends: perception.yaml
channels:
  oracle_path: null
  goal: {kind: slot, meta_max: 512}
  nav_status: {kind: slot, meta_max: 2048}  # with the newest 50 bumps, for the path stage
  path: {kind: slot, meta_max: 512, arrays: {points: {dtype: float64, shape: [256, 2]}}}  # P = 256 points at most
  # each request's picture (verify: the candidate's best view, its expanded box in red) rides in shared
  # memory, at most 320x240 (IH x IW: a larger frame is scaled down to fit); 32 x 230 KB
  vlm_requests: {kind: ring, depth: 32, meta_max: 4096, arrays: {image: {dtype: uint8, shape: [240, 320, 3]}}}
  vlm_answers: {kind: ring, depth: 32, meta_max: 2048}
  truth: {kind: slot, meta_max: 2048}  # privileged: only the `oracle` VLM stand-in reads it
  queries: {kind: slot, meta_max: 512}  # the planner's confirmed synonyms, to the detector
stages:
  oracle: null
  detect: null
  sim:
    writes: [state, obs, truth]
    params: {agent: rtnav, cmd_timeout_s: 0.5}
    restart: {policy: never, on_give_up: stop}  # the clock: nothing is measured without it
  detector:
    impl: stages.detect.stage:DetectStage
    trigger: obs
    budget_ms: 200
    threads: 1
    reads: [obs, queries]
    writes: [detections]
    params: {backend: {name: centernet, runner: auto-512}}  # bf16 at 512 with native bf16, else fast (docs/perception.md)
    restart: {policy: on-failure, max: 3, backoff_s: 0.5, on_give_up: stop}
    latency: {lognormal: {median_ms: 59, sigma: 0.17, floor_ms: 40}}  # auto-512 (bf16): docs/results/agent-rtnav-defaults30-512
  mapper:
    # the objects carry 4 candidates' best-view frames (verify pictures) and the newest frame of each of
    # 8 heading sectors at 160x120 (choose panels): 1.4 MB a message
    params: {min_obstacle_height: 0.15, best_views: 4, looks: 8}
    latency: {lognormal: {median_ms: 41, sigma: 0.64, floor_ms: 20}}
    restart: {policy: on-failure, max: 3, backoff_s: 0.5, on_give_up: stop}
  planner:
    impl: stages.planning.stage:PlannerStage
    rate_hz: 10
    budget_ms: 50
    reads: [state, frontiers, objects, nav_status, vlm_answers]
    writes: [goal, vlm_requests, queries]
    # The synonyms step is off with Gemma 3 270M: measured on the six categories, it proposes
    # "mattress" for bed, then confirms "remote" as a tv (p_yes 0.59) and answers toilet with a list
    # that never closes (docs/agent.md). On with the oracle stand-in (rtnav-oracle.yaml).
    # Who accepts a candidate, chosen on the calibration set (`python -m stages.planning.calibrate`: the
    # candidates CenterNet, this graph's runner, and the object graph propose on the 30 `val` scenes;
    # docs/agent.md, "Calibrating the verifiers"). Rebuilt with `auto-512` at 5356fc1 (bf16 here: 246
    # candidates, 54 of them false; docs/results/calibration-512): the rule is each category's own
    # threshold on the detector's best score (precision >= 0.9 on its candidates; beds, 12 candidates,
    # keep the global 0.401) with vetoes (a label of the object graph's votes that marks >= 3 false
    # candidates of a category and <= 20% targets: a chair also seen as a bed, bench or couch, a toilet
    # also seen as a couch, refrigerator or sink is not accepted). Judged on scenes held out of the
    # choice (5 folds): precision 0.97 [0.93, 0.98], recall 0.89 (6 false, 170 true accepted); the
    # global threshold alone 0.89 [0.84, 0.93], 0.94 (22 false). The rule (per category, vetoes) was
    # chosen on the `fast-320` set before (docs/agent.md, "One threshold or one per category",
    # "Confusers"); only its numbers are chosen again here. Gemma 3 270M reads the words only and does
    # not separate them: at precision >= 0.9 (p_yes 0.71) its recall is 0.19. Its threshold stays
    # calibrated for `--set stages.planner.params.policy.verifier.name=vlm` (an image-capable `openai`
    # backend: calibrate it again). The VLM still chooses the frontiers.
    params:
      policy:
        verifier:
          name: detector
          min_score: 0.401
          by_category: {chair: 0.5, couch: 0.431, plant: 0.271, toilet: 0.461, tv: 0.55}
          veto: {chair: [bed, bench, couch], toilet: [couch, refrigerator, sink]}
        accept_p_yes: 0.71
        reject_p_yes: 0.56
      synonyms: false
    restart: {policy: on-failure, max: 3, backoff_s: 0.5, on_give_up: stop}
    latency: {lognormal: {median_ms: 0.75, sigma: 0.26, floor_ms: 0.3}}
  path:  # fast marching off the control loop: nav never waits for a plan (a long plan skips states)
    impl: stages.nav.path_stage:PathStage
    trigger: state
    budget_ms: 100
    threads: 1
    reads: [state, map, goal, nav_status]
    writes: [path]
    restart: {policy: on-failure, max: 3, backoff_s: 0.2, on_give_up: stop}
    latency: {lognormal: {median_ms: 0.36, sigma: 2.0, floor_ms: 0.2}}  # a replan now and then (p95 11 ms)
  nav:
    impl: stages.nav.stage:NavStage
    trigger: state
    budget_ms: 30
    threads: 1
    reads: [state, path, goal]
    writes: [cmd, nav_status]
    restart: {policy: on-failure, max: 3, backoff_s: 0.2, on_give_up: stop}
    latency: {lognormal: {median_ms: 1.1, sigma: 0.77, floor_ms: 0.5}}
  vlm:
    impl: stages.vlm.stage:VlmStage
    rate_hz: 20
    budget_ms: 50  # a step hands requests to the model's thread and collects answers (p99 9.6 ms here)
    threads: 1
    reads: {requests: vlm_requests, truth: truth}
    writes: {answers: vlm_answers}
    params: {backend: {name: local}}
    # lockstep: each request's latency (stamp to answer, queueing included) as the defaults measured
    # Gemma's; the stage's own steps take no virtual time
    latency:
      kinds:
        choose: {lognormal: {median_ms: 2400, sigma: 0.26, floor_ms: 800}}
        verify: {lognormal: {median_ms: 3450, sigma: 0.47, floor_ms: 800}}
        synonyms: {lognormal: {median_ms: 3000, sigma: 0.4, floor_ms: 800}}
    restart: {policy: on-failure, max: 3, backoff_s: 1.0, on_give_up: continue}  # the planner falls back
