# A toy chain for the runtime itself: camera -> relay -> slow detector-like stage.
# Rates and sizes fit this 2-core machine: 320x240 RGB at 30 Hz.
clock: real
channels:
  frames:
    kind: slot
    cells: 3
    meta_max: 256
    arrays:  # the source writes whatever its channel holds
      rgb: {dtype: uint8, shape: [240, 320, 3]}
  relayed: {kind: slot, meta_max: 256}  # the pass-throughs carry the arrays of what they read
  detections: {kind: ring, depth: 16, meta_max: 256}
stages:
  camera:
    impl: stages.toy:FrameSource
    rate_hz: 30
    budget_ms: 10
    writes: [frames]
  relay:
    impl: stages.toy:PassThrough
    trigger: in
    budget_ms: 5
    reads: {in: frames}
    writes: {out: relayed}
  detector:
    impl: stages.toy:Slow
    rate_hz: 5
    budget_ms: 150
    reads: {in: relayed}
    writes: {out: detections}
    params: {work_ms: 120, mode: sleep}
    restart: {policy: on-failure, max: 3, backoff_s: 0.5}
