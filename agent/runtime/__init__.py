"""One robot's process: the step loop, its pacing (lockstep / realtime), orders, counters."""
