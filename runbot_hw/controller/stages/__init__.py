"""Pure controller stages: no I/O, no wall clock; state is passed in and returned."""
