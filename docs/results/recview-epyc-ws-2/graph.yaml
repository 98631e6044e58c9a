clock: real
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
    meta_max: 1024
    cells: 3
    depth: 8
    policy: overwrite
    max_readers: 8
  oracle_path:
    kind: slot
    arrays:
      path:
        dtype: float64
        shape:
        - 256
        - 2
    meta_max: 256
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
    arrays: {}
    meta_max: 65536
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
      oracle_path: oracle_path
    params:
      width: 320
      height: 240
      camera_hz: 10
      agent: oracle
      shading: lit
      episodes: data/objectnav/val_mini/val_mini.json.gz
      limit: 1
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: continue
    cpu: null
    threads: null
    inputs: copy
    latency: null
  oracle:
    impl: stages.oracle.stage:OracleStage
    rate_hz: null
    trigger: state
    budget_ms: 10.0
    reads:
      state: state
      oracle_path: oracle_path
    writes:
      cmd: cmd
    params: {}
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: continue
    cpu: null
    threads: null
    inputs: copy
    latency: null
  detect:
    impl: stages.detect.stage:DetectStage
    rate_hz: null
    trigger: obs
    budget_ms: 200.0
    reads:
      obs: obs
    writes:
      detections: detections
    params:
      backend:
        name: centernet
        runner: auto-320
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: continue
    cpu: null
    threads: 1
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
    params: {}
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: continue
    cpu: null
    threads: 1
    inputs: copy
    latency: null
  viewer:
    impl: stages.record.view:Viewer
    rate_hz: 30.0
    trigger: null
    budget_ms: 100.0
    reads:
      state: state
      obs: obs
      detections: detections
      map: map
      frontiers: frontiers
    writes: {}
    params:
      channels:
        state:
          kind: slot
          convert: state
        obs:
          kind: slot
          convert: obs
        detections:
          kind: slot
          convert: detections
        map:
          kind: slot
          convert: map
        frontiers:
          kind: slot
          convert: frontiers
      port: 8765
      rrd: null
    restart:
      policy: never
      max: 3
      backoff_s: 0.5
      on_give_up: continue
    cpu: null
    threads: null
    inputs: copy
    latency: null
