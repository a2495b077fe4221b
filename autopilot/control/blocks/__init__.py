"""Pure-math building blocks of the papers' controllers (no clocks, sockets, files or prints)."""
