"""The operator's side: mission server, CLI commands, live status."""
