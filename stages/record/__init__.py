"""Recording, replay and the live view: pipeline channels to MCAP and back, and to the Foxglove app.

`raw` (the pipeline's own messages, exactly), `convert` (Foxglove messages from pipeline messages,
shared by both sinks), `sink` (what the sinks share), `recorder` and `replay` (the stages),
`recording` (reading a file back), `view` and `rerun_sink` (the live view's stage), `transform` and
`view_transform` (the graph changes `--record`, `replay` and `--view` make), `cli` (those commands).
See docs/recording.md.
"""
