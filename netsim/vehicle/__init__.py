"""The simulated vehicles: a kinematic MAVLink emulator that plays the autopilot."""
