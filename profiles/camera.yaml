# A camera off the simulator: an OpenCV source (stages/camera) publishing RGB, and a preview that
# counts the frames it sees (its rate and blind gaps are in the profile; the newest frame is saved
# as RUN/preview.png). docs/camera.md has the params.
# The source: a webcam by its index (/dev/video0 is the default: `source: 0`), a video file, or a stream URL:
#   python -m pipeline run profiles/camera.yaml --duration 10 --set stages.camera.params.source=0    # a webcam
#   python -m pipeline run profiles/camera.yaml --set stages.camera.params.source=clip.mp4           # to its end
#   python -m pipeline run profiles/camera.yaml --duration 10 --set stages.camera.params.source=rtsp://host:8554/cam
# The camera's timer runs faster than the source (up to 30 fps), so that no frame waits for a tick long
# enough to be superseded; 320x240 fits a 2-core machine.
clock: real
channels:
  frames: {kind: slot}  # rgb: uint8[240, 320, 3], from the camera's port and params
stages:
  camera:
    impl: stages.camera.stage:CameraStage
    rate_hz: 60
    budget_ms: 5
    writes: [frames]
    params: {source: 0, width: 320, height: 240}
    restart: {policy: on-failure, max: 3, backoff_s: 1.0}  # a stalled stream is opened again
  preview:
    impl: stages.camera.preview:PreviewStage
    trigger: frames
    budget_ms: 10
    reads: [frames]
