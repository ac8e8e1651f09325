"""Control layer: walker state machine, safety supervisor, EMG gating, fatigue
estimation and intensity control (built on the client facade in stimulator/)."""
