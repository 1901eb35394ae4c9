"""Vision: capture → detect → annotate → encode, in its own process so the control loop never waits."""
