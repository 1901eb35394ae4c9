"""The flight core: attitude estimator, PID, mixer and the fixed-rate loop; pure math, explicitly clocked."""
