"""The agent's links to the ground: MAVLink telemetry and commands, and the frame/detection stream."""
