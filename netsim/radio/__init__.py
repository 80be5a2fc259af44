"""The simulated radio: the range-gated relay and the lockstep clock."""
