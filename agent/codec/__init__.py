"""Wire formats: the binary radio messages and the mission JSON (encode/decode only here)."""
