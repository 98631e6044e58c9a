# Perception alongside the oracle driver (profiles/oracle.yaml, extended here): the sim renders
# 320x240 RGB-D at 5 Hz; CenterNet detects on whatever frame is newest when it is free (about 5-10
# Hz on 2 cores at its 512x512 input); the mapper folds every frame into the 1000x1000 obstacle map,
# extracts frontiers and folds each new detection into the object graph. The oracle drives, so
# perception is measured, not yet used.
#   python -m pipeline run profiles/perception.yaml --episodes data/objectnav/val_mini/val_mini.json.gz --limit 1
extends: oracle.yaml
channels:  # arrays from the writers' ports; the sizes no param sets are set here
  detections:
    kind: slot
    meta_max: 2048
    arrays:  # K = 16 detections a message (boxes, masks: the detector's port; H, W: the camera's)
      scores: {dtype: float32, shape: [16]}
  map:
    kind: slot
    meta_max: 256
    arrays:  # S = 1000 cells a side (explored, navigable: the same)
      obstacles: {dtype: bool, shape: [1000, 1000]}
  frontiers:
    kind: slot
    meta_max: 1024
    arrays:  # F = 32 frontiers at most
      waypoints: {dtype: float64, shape: [32, 2]}
  objects:
    kind: slot
    meta_max: 65536
stages:
  sim:
    params: {width: 320, height: 240, camera_hz: 10, shading: lit}  # lit: baked at setup (6-9 s a scene)
  detect:
    impl: stages.detect.stage:DetectStage
    trigger: obs
    budget_ms: 200
    threads: 1
    reads: [obs]
    writes: [detections]
    params: {backend: {name: centernet, runner: auto-512}}  # bf16 at 512 with native bf16, else fast (docs/perception.md: runner variants)
  mapper:
    impl: stages.mapping.stage:MapperStage
    trigger: obs
    budget_ms: 50
    threads: 1
    reads: [obs, detections]
    writes: [map, frontiers, objects]
