"""The VLM stage: serves `verify`, `choose` and `synonyms` requests from a ring without blocking the
stages that ask, through one of three backends (`local` Gemma in process, `openai` any
OpenAI-compatible server, `oracle` a ground-truth STAND-IN)."""
