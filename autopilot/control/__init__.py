"""Controllers and their building blocks; pure code (no sockets, clocks or files)."""
