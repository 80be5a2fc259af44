"""The Zenoh edge: key expressions, the session config, callbacks-to-queue, the inbox."""
