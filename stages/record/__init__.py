"""Recording, replay and the live view: pipeline channels to MCAP and back, and to the Foxglove app.

`raw` (the pipeline's own messages, exactly), `convert` (Foxglove messages from pipeline messages,
shared by both sinks), `recorder` and `replay` (the stages), `view` (the live view's stage),
`transform` (the graph changes `--record`, `--view` and `replay` make), `cli` (those commands).
"""
