"""Reference signals and (later) modes and missions; pure code."""
