clock: lockstep
seed: 0
channels:
  cmd:
    kind: slot
    arrays:
      cmd:
        dtype: float64
        shape:
        - 3
    meta_max: 256
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  state:
    kind: slot
    arrays:
      pose:
        dtype: float64
        shape:
        - 4
    meta_max: 512
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  obs:
    kind: slot
    arrays:
      rgb:
        dtype: uint8
        shape:
        - 240
        - 320
        - 3
      depth:
        dtype: float32
        shape:
        - 240
        - 320
      pose:
        dtype: float64
        shape:
        - 4
      instance:
        dtype: int32
        shape:
        - 240
        - 320
      category:
        dtype: int32
        shape:
        - 240
        - 320
    meta_max: 1024
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  detections:
    kind: slot
    arrays:
      boxes:
        dtype: float32
        shape:
        - 16
        - 4
      scores:
        dtype: float32
        shape:
        - 16
      masks:
        dtype: bool
        shape:
        - 16
        - 240
        - 320
      depth:
        dtype: float32
        shape:
        - 240
        - 320
      pose:
        dtype: float64
        shape:
        - 4
    meta_max: 2048
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  map:
    kind: slot
    arrays:
      obstacles:
        dtype: bool
        shape:
        - 1000
        - 1000
      explored:
        dtype: bool
        shape:
        - 1000
        - 1000
      navigable:
        dtype: bool
        shape:
        - 1000
        - 1000
    meta_max: 256
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  frontiers:
    kind: slot
    arrays:
      waypoints:
        dtype: float64
        shape:
        - 32
        - 2
    meta_max: 1024
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  objects:
    kind: slot
    arrays:
      views:
        dtype: uint8
        shape:
        - 4
        - 240
        - 320
        - 3
      looks:
        dtype: uint8
        shape:
        - 8
        - 120
        - 160
        - 3
    meta_max: 65536
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  goal:
    kind: slot
    arrays: {}
    meta_max: 512
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  nav_status:
    kind: slot
    arrays: {}
    meta_max: 2048
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  path:
    kind: slot
    arrays:
      points:
        dtype: float64
        shape:
        - 256
        - 2
    meta_max: 512
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  vlm_requests:
    kind: ring
    arrays:
      image:
        dtype: uint8
        shape:
        - 240
        - 320
        - 3
    meta_max: 4096
    cells: 3
    depth: 32
    policy: overwrite
    max_readers: 8
  vlm_answers:
    kind: ring
    arrays: {}
    meta_max: 2048
    cells: 3
    depth: 32
    policy: overwrite
    max_readers: 8
  truth:
    kind: slot
    arrays: {}
    meta_max: 2048
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  queries:
    kind: slot
    arrays: {}
    meta_max: 512
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
stages:
  sim:
    impl: stages.sim.stage:SimStage
    rate_hz: 30.0
    trigger: null
    budget_ms: 30.0
    reads:
      cmd: cmd
    writes:
      state: state
      obs: obs
      truth: truth
    params:
      width: 320
      height: 240
      camera_hz: 10
      agent: rtnav
      shading: lit
      cmd_timeout_s: 0.5
      episodes: data/objectnav/val_mini/val_mini.json.gz
      first: 12
      stride: 1
      limit: 3
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: stop
    cpu: null
    threads: null
    inputs: copy
    latency: null
  mapper:
    impl: stages.mapping.stage:MapperStage
    rate_hz: null
    trigger: obs
    budget_ms: 50.0
    reads:
      obs: obs
      detections: detections
    writes:
      map: map
      frontiers: frontiers
      objects: objects
    params:
      min_obstacle_height: 0.15
      best_views: 4
      looks: 8
    restart:
      policy: on-failure
      max: 3
      backoff_s: 0.5
      on_give_up: stop
    cpu: null
    threads: 1
    inputs: copy
    latency:
      fixed_ms: null
      lognormal:
        median_ms: 46.0
        sigma: 0.3
        floor_ms: 20.0
      empirical: null
      measured: false
      per_candidate_ms: 0.0
      kinds: {}
  detector:
    impl: stages.detect.stage:DetectStage
    rate_hz: null
    trigger: obs
    budget_ms: 200.0
    reads:
      obs: obs
      queries: queries
    writes:
      detections: detections
    params:
      backend:
        name: semantic
    restart:
      policy: on-failure
      max: 3
      backoff_s: 0.5
      on_give_up: stop
    cpu: null
    threads: 1
    inputs: copy
    latency:
      fixed_ms: null
      lognormal:
        median_ms: 10.0
        sigma: 0.36
        floor_ms: 5.0
      empirical: null
      measured: false
      per_candidate_ms: 0.0
      kinds: {}
  planner:
    impl: stages.planning.stage:PlannerStage
    rate_hz: 10.0
    trigger: null
    budget_ms: 50.0
    reads:
      state: state
      frontiers: frontiers
      objects: objects
      nav_status: nav_status
      vlm_answers: vlm_answers
    writes:
      goal: goal
      vlm_requests: vlm_requests
      queries: queries
    params:
      policy:
        verifier:
          name: vlm
        accept_p_yes: 0.9
        reject_p_yes: 0.5
      synonyms: true
    restart:
      policy: on-failure
      max: 3
      backoff_s: 0.5
      on_give_up: stop
    cpu: null
    threads: null
    inputs: copy
    latency:
      fixed_ms: null
      lognormal:
        median_ms: 0.75
        sigma: 0.26
        floor_ms: 0.3
      empirical: null
      measured: false
      per_candidate_ms: 0.0
      kinds: {}
  path:
    impl: stages.nav.path_stage:PathStage
    rate_hz: null
    trigger: state
    budget_ms: 100.0
    reads:
      state: state
      map: map
      goal: goal
      nav_status: nav_status
    writes:
      path: path
    params: {}
    restart:
      policy: on-failure
      max: 3
      backoff_s: 0.2
      on_give_up: stop
    cpu: null
    threads: 1
    inputs: copy
    latency:
      fixed_ms: null
      lognormal:
        median_ms: 0.36
        sigma: 2.0
        floor_ms: 0.2
      empirical: null
      measured: false
      per_candidate_ms: 0.0
      kinds: {}
  nav:
    impl: stages.nav.stage:NavStage
    rate_hz: null
    trigger: state
    budget_ms: 30.0
    reads:
      state: state
      path: path
      goal: goal
    writes:
      cmd: cmd
      nav_status: nav_status
    params: {}
    restart:
      policy: on-failure
      max: 3
      backoff_s: 0.2
      on_give_up: stop
    cpu: null
    threads: 1
    inputs: copy
    latency:
      fixed_ms: null
      lognormal:
        median_ms: 1.1
        sigma: 0.77
        floor_ms: 0.5
      empirical: null
      measured: false
      per_candidate_ms: 0.0
      kinds: {}
  vlm:
    impl: stages.vlm.stage:VlmStage
    rate_hz: 20.0
    trigger: null
    budget_ms: 50.0
    reads:
      requests: vlm_requests
      truth: truth
    writes:
      answers: vlm_answers
    params:
      backend:
        name: oracle
    restart:
      policy: on-failure
      max: 3
      backoff_s: 1.0
      on_give_up: continue
    cpu: null
    threads: 1
    inputs: copy
    latency: null
