"""The controller: the tick loop, the state machine, the grip law, safety, backends and baselines
(docs/controller.md)."""
